"""Upload memory benchmark: a real gunicorn worker receives hostile uploads; its resident memory is tracked.

Sends, to ``POST /api/v1/trials/`` of a throwaway server (SQLite, DEBUG off, its own var folder):

1. a zip bomb: a few MB of zip whose ``keypoints.csv`` inflates to 4 GiB, all else valid;
2. a bundle naming a 2 GB video (bytes, not a decodable stream: what is measured is receiving,
   unpacking and checking it);
3. a valid bundle plus a 1.5 GB member that trial.json does not name;
4. a request whose Content-Length is over the limit (the time until the refusal is printed).

For each: the status, the answer's first words, and the worker's peak resident memory above its
resting level, sampled every 20 ms from /proc. Target (issue 10): under 300 MB each.

    .venv/bin/python scripts/bench_uploads.py [--keep FOLDER]
"""

from __future__ import annotations

import argparse
import http.client
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
import uuid
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent
GIB = 1024**3


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _trial_json(bundle: Path, **changes: object) -> bytes:
    """The synthetic bundle's trial.json with ``changes`` (a value of None drops the field)."""
    doc = json.loads((bundle / "trial.json").read_text())
    doc.update(changes)
    return json.dumps({k: v for k, v in doc.items() if v is not None}).encode()


def _write_member(archive: zipfile.ZipFile, name: str, size: int, *, block: bytes) -> None:
    """``size`` bytes of ``block`` repeated, streamed into the archive (compressed as the archive is)."""
    with archive.open(name, "w", force_zip64=True) as out:
        left = size
        while left > 0:
            piece = block[: min(len(block), left)]
            out.write(piece)
            left -= len(piece)


def build_inputs(folder: Path, bundle: Path) -> dict[str, Path]:
    """The three hostile zips, written once (several GB: minutes on a slow disk)."""
    zeros, noise = b"0" * (1 << 20), os.urandom(1 << 20)
    made = {}
    bomb = folder / "bomb.zip"
    with zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
        for path in sorted(bundle.iterdir()):
            if path.name != "keypoints.csv":
                zf.write(path, path.name)
        _write_member(zf, "keypoints.csv", 4 * GIB, block=zeros)
    made["zip bomb (4 GiB keypoints.csv)"] = bomb
    video = folder / "video.zip"
    with zipfile.ZipFile(video, "w", zipfile.ZIP_STORED) as zf:
        zf.writestr("trial.json", _trial_json(bundle, keypoints=None, stereo_video="stereo.mp4"))
        for name in ("calibration.conf", "encoder.csv", "force_plate.csv"):
            zf.write(bundle / name, name)
        _write_member(zf, "stereo.mp4", 2 * 10**9, block=noise)
    made["2 GB video"] = video
    extra = folder / "extra.zip"
    with zipfile.ZipFile(extra, "w", zipfile.ZIP_STORED) as zf:
        for path in sorted(bundle.iterdir()):
            zf.write(path, path.name)
        _write_member(zf, "extra.bin", 15 * 10**8, block=noise)
    made["1.5 GB unnamed member"] = extra
    return made


class _Peak(threading.Thread):
    """Samples a process's resident memory until stopped; ``peak`` in bytes."""

    def __init__(self, pid: int) -> None:
        super().__init__(daemon=True)
        self.pid, self.peak, self.done = pid, 0, threading.Event()

    def run(self) -> None:
        while not self.done.is_set():
            self.peak = max(self.peak, rss(self.pid))
            time.sleep(0.02)


def rss(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    return 0


def post_zip(port: int, token: str, session: int, archive: Path, *, claimed_length: int | None = None):
    """Stream a multipart upload of ``archive``; returns (status, body, seconds)."""
    boundary = uuid.uuid4().hex
    head = (
        f'--{boundary}\r\nContent-Disposition: form-data; name="session"\r\n\r\n{session}\r\n'
        f'--{boundary}\r\nContent-Disposition: form-data; name="bundle"; filename="{archive.name}"\r\n'
        "Content-Type: application/zip\r\n\r\n"
    ).encode()
    tail = f"\r\n--{boundary}--\r\n".encode()
    length = claimed_length or len(head) + archive.stat().st_size + len(tail)

    def body():
        yield head
        with open(archive, "rb") as handle:
            while block := handle.read(1 << 20):
                yield block
        yield tail

    connection = http.client.HTTPConnection("127.0.0.1", port, timeout=600)
    headers = {
        "Authorization": f"Token {token}",
        "Content-Type": f"multipart/form-data; boundary={boundary}",
        "Content-Length": str(length),
    }
    start = time.monotonic()
    try:
        connection.request("POST", "/api/v1/trials/", body=body(), headers=headers)
    except (BrokenPipeError, ConnectionResetError):
        pass  # the server answered and closed before the body was through: read its answer
    response = connection.getresponse()
    text = response.read().decode(errors="replace")
    return response.status, text, time.monotonic() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--keep", type=Path, help="reuse (or keep) the generated zips in this folder")
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="aclpress-bench-uploads-"))
    inputs_dir = args.keep or work / "inputs"
    inputs_dir.mkdir(parents=True, exist_ok=True)
    env = dict(
        os.environ,
        DEBUG="0",
        SECRET_KEY="bench-uploads-only",
        ACLPRESS_HTTPS="0",
        ACLPRESS_VAR_DIR=str(work / "var"),
        DATABASE_URL=f"sqlite:///{work / 'db.sqlite3'}",
        ALLOWED_HOSTS="127.0.0.1",
    )
    env.pop("CELERY_BROKER_URL", None)
    manage = [str(BIN / "python"), "manage.py"]
    subprocess.run([*manage, "migrate", "-v0"], cwd=ROOT, env=env, check=True)
    subprocess.run(
        [*manage, "add_clinic_user", "Bench clinic", "bench", "--password", "bench-uploads-1", "--admin"],
        cwd=ROOT,
        env=env,
        check=True,
        stdout=subprocess.DEVNULL,
    )
    setup = (
        "import datetime, django; django.setup()\n"
        "from django.contrib.auth import get_user_model\n"
        "from rest_framework.authtoken.models import Token\n"
        "from patients.models import Clinic, Patient\nfrom sessions.models import Session\n"
        "p = Patient.objects.create(clinic=Clinic.objects.get(), code='B01', group='control')\n"
        "s = Session.objects.create(patient=p, week=1, date=datetime.date(2026, 1, 5))\n"
        "print(Token.objects.create(user=get_user_model().objects.get()).key, s.pk)\n"
    )
    setup_env = dict(env, DJANGO_SETTINGS_MODULE="aclpress_web.settings")
    token, session = subprocess.run(
        [str(BIN / "python"), "-c", setup], cwd=ROOT, env=setup_env, check=True, capture_output=True, text=True
    ).stdout.split()
    bundle = work / "synth"
    subprocess.run(
        [str(BIN / "python"), "-m", "estimation", "synth", str(bundle), "--seed", "3", "--small"],
        cwd=ROOT,
        check=True,
        stdout=subprocess.DEVNULL,
    )
    inputs = build_inputs(inputs_dir, bundle / "P01" / "week01" / "left_50")
    port = _free_port()
    server = subprocess.Popen(
        [
            str(BIN / "gunicorn"),
            "aclpress_web.wsgi",
            "--bind",
            f"127.0.0.1:{port}",
            "--workers",
            "1",
            "--timeout",
            "600",
        ],
        cwd=ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        time.sleep(3)
        worker = int(subprocess.run(["pgrep", "-P", str(server.pid)], capture_output=True, text=True).stdout.split()[0])
        print(f"{'upload':34} {'status':>6} {'s':>6} {'peak RSS growth':>16}  answer")
        for label, archive in [*inputs.items(), ("Content-Length over the limit", inputs["2 GB video"])]:
            claimed = 10 * GIB if label.startswith("Content-Length") else None
            base = rss(worker)
            sampler = _Peak(worker)
            sampler.start()
            status, text, seconds = post_zip(port, token, int(session), archive, claimed_length=claimed)
            sampler.done.set()
            sampler.join()
            growth = (sampler.peak - base) / 1024**2
            print(f"{label:34} {status:>6} {seconds:6.1f} {growth:13.0f} MB  {text[:90]}")
    finally:
        server.terminate()
        server.wait(timeout=30)
        shutil.rmtree(work / "var", ignore_errors=True)
        if args.keep is None:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
