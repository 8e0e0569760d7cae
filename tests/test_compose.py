"""The production stack, started for real: ``make compose-test`` (``make test`` runs it where Docker works).

docker compose builds the images (from Debian's packages here: ``scripts/debian_images.sh``),
starts PostgreSQL, Redis, an S3 server, the web, beat and two worker containers, and this test
then works through 127.0.0.1 only, as a clinic's client would: login, a page and its Plotly
script, a keypoint bundle and a video bundle uploaded by the REST API, their results, CSV and C3D.
It checks the bucket holds the files, that each trial ran once on one worker, that a worker
killed mid-trial loses nothing, and that restarting the web and the database loses nothing. Each
step prints its time. Everything is torn down at the end, volumes included.
"""

from __future__ import annotations

import json
import os
import re
import secrets
import shlex
import socket
import subprocess
import time
from pathlib import Path

import pytest
import requests

from tests.conftest import zip_folder
from tests.footage import stereo_bundle

pytestmark = pytest.mark.compose
ROOT = Path(__file__).resolve().parents[1]
PROJECT = "aclpress-compose-test"
FILES = os.environ.get("ACLPRESS_COMPOSE_FILES", "docker-compose.yml deploy/compose.debian.yml").split()
#: Health, a trial and a recovery each get this long (s) before the test gives up: the stack on this
#: 2-core machine starts in under a minute, and a takeover needs the 30-s stale interval and a sweep.
PATIENCE_S = 240
TERMINAL = {"done", "failed"}


def _compose_command() -> list[str]:
    if os.environ.get("COMPOSE"):
        return shlex.split(os.environ["COMPOSE"])
    v2 = subprocess.run(["docker", "compose", "version"], capture_output=True)
    return ["docker", "compose"] if v2.returncode == 0 else ["docker-compose"]


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


class Stack:
    """The compose project: commands, containers and the web's address on 127.0.0.1."""

    def __init__(self) -> None:
        self.port = _free_port()
        self.env = dict(
            os.environ,
            SECRET_KEY=secrets.token_urlsafe(32),
            ACLPRESS_HTTP_PORT=str(self.port),
            ACLPRESS_BASE_IMAGE=os.environ.get("ACLPRESS_BASE_IMAGE", "aclpress-debian:bookworm"),
        )
        self.base = [*_compose_command(), "-p", PROJECT, *(arg for f in FILES for arg in ("-f", f))]
        self.url = f"http://127.0.0.1:{self.port}"
        self.started = time.monotonic()

    def run(self, *args: str, timeout: float = 900) -> str:
        done = subprocess.run(
            [*self.base, *args], cwd=ROOT, env=self.env, capture_output=True, text=True, timeout=timeout
        )
        assert done.returncode == 0, f"{' '.join(args)}:\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
        return done.stdout

    def containers(self, service: str) -> list[str]:
        return self.run("ps", "-q", service).split()

    def manage(self, *args: str) -> str:
        return self.run("exec", "-T", "web", "python", "manage.py", *args)

    def shell(self, code: str) -> object:
        """Run ``code`` in the web container's Django shell; it prints one JSON document."""
        return json.loads(self.manage("shell", "-c", code).strip().splitlines()[-1])

    def wait_healthy(self, services: tuple[str, ...]) -> None:
        deadline = time.monotonic() + PATIENCE_S
        while True:
            states = {}
            for service in services:
                for container in self.containers(service) or [f"{service}?"]:
                    inspected = subprocess.run(
                        [
                            "docker",
                            "inspect",
                            "-f",
                            "{{if .State.Health}}{{.State.Health.Status}}{{else}}{{.State.Status}}{{end}}",
                            container,
                        ],
                        capture_output=True,
                        text=True,
                    )
                    states[f"{service}:{container[:12]}"] = inspected.stdout.strip() or "missing"
            if all(state == "healthy" for state in states.values()):
                return
            assert time.monotonic() < deadline, (
                f"not healthy after {PATIENCE_S} s: {states}\n{self.run('logs', '--tail', '40')}"
            )
            time.sleep(2)


class Client:
    """The REST API with a token, through 127.0.0.1."""

    def __init__(self, url: str, token: str) -> None:
        self.url, self.http = url, requests.Session()
        self.http.headers["Authorization"] = f"Token {token}"

    def get(self, path: str, **kwargs) -> requests.Response:
        return self.http.get(self.url + path, timeout=60, **kwargs)

    def post(self, path: str, **kwargs) -> requests.Response:
        return self.http.post(self.url + path, timeout=300, **kwargs)

    def upload(self, session_id: int, bundle: Path) -> int:
        with open(bundle, "rb") as handle:
            response = self.post(
                "/api/v1/trials/", data={"session": session_id}, files={"bundle": (bundle.name, handle)}
            )
        assert response.status_code == 201, response.text
        return response.json()["id"]

    def wait_terminal(self, trial_ids: list[int]) -> dict[int, dict]:
        deadline = time.monotonic() + PATIENCE_S
        while True:
            trials = {pk: self.get(f"/api/v1/trials/{pk}/").json() for pk in trial_ids}
            if all(t["status"] in TERMINAL for t in trials.values()):
                return trials
            assert time.monotonic() < deadline, f"not finished after {PATIENCE_S} s: {trials}"
            time.sleep(1)


def _runs(stack: Stack, trial_ids: list[int]) -> dict[int, list[tuple[str, str]]]:
    """Each trial's estimation runs as (status, host), oldest first."""
    found = stack.shell(
        "import json; from sessions.models import EstimationRun; "
        f"runs = EstimationRun.objects.filter(trial_id__in={trial_ids!r}).order_by('pk'); "
        "print(json.dumps([[r.trial_id, r.status, r.host] for r in runs]))"
    )
    runs: dict[int, list[tuple[str, str]]] = {pk: [] for pk in trial_ids}
    for trial_id, status, host in found:
        runs[trial_id].append((status, host.split(":")[0]))
    return runs


def _bucket_keys(stack: Stack) -> set[str]:
    return set(
        stack.shell(
            "import json; from django.core.files.storage import default_storage as s; "
            "print(json.dumps([o.key for o in s.bucket.objects.all()]))"
        )
    )


def _stored_names(stack: Stack, trial_ids: list[int]) -> set[str]:
    return set(
        stack.shell(
            "import json; from sessions.models import TrialFile; "
            f"print(json.dumps([f.file.name for f in TrialFile.objects.filter(trial_id__in={trial_ids!r})]))"
        )
    )


def _worker_hosts(stack: Stack) -> dict[str, str]:
    """Each worker container's host name (what a run records) and its id."""
    hosts = {}
    for container in stack.containers("worker"):
        inspected = subprocess.run(
            ["docker", "inspect", "-f", "{{.Config.Hostname}}", container], capture_output=True, text=True
        )
        hosts[inspected.stdout.strip()] = container
    return hosts


def _log_in_and_load_a_page(stack: Stack) -> Client:
    """The login page, a page and its Plotly script, as a browser gets them; then an API token."""
    stack.manage("add_clinic_user", "Compose Clinic", "therapist", "--password", "compose-pass-1", "--admin")
    browser = requests.Session()
    assert browser.get(stack.url + "/accounts/login/", timeout=30).status_code == 200
    credentials = {"username": "therapist", "password": "compose-pass-1"}
    home = browser.post(
        stack.url + "/accounts/login/",
        data=credentials | {"csrfmiddlewaretoken": browser.cookies["csrftoken"]},
        timeout=30,
    )
    assert home.status_code == 200
    assert home.url.rstrip("/") == stack.url, home.url
    script = re.search(r'src="(/static/plotly-[^"]+/plotly\.min\.js)"', home.text).group(1)  # the page's own
    plotly = browser.get(stack.url + script, timeout=30)
    assert plotly.status_code == 200 and "immutable" in plotly.headers["Cache-Control"]
    assert len(plotly.content) > 1_000_000
    token = requests.post(stack.url + "/api/v1/auth/token/", data=credentials, timeout=30).json()["token"]
    return Client(stack.url, token)


def _a_patients_session(api: Client) -> tuple[int, int]:
    patient = api.post(
        "/api/v1/patients/", json={"code": "C01", "group": "aclr", "involved_leg": "left", "mass_kg": 75.0}
    )
    assert patient.status_code == 201, patient.text
    session = api.post("/api/v1/sessions/", json={"patient": patient.json()["id"], "date": "2026-12-01", "week": 1})
    assert session.status_code == 201, session.text
    return patient.json()["id"], session.json()["id"]


def _downloads(api: Client, patient_id: int, trial_id: int) -> None:
    results = api.get(f"/api/v1/trials/{trial_id}/results/")
    assert results.status_code == 200
    assert results.json()["reps"]["estimated"] > 0
    csv = api.get(f"/api/v1/patients/{patient_id}/progress/?format=csv")
    assert csv.status_code == 200
    assert csv.headers["Content-Type"].startswith("text/csv")
    c3d = api.get(f"/api/v1/trials/{trial_id}/c3d/")
    assert c3d.status_code == 200
    assert c3d.content[1] == 0x50  # C3D's header: the parameter block's key


def _each_ran_once(stack: Stack, trial_ids: list[int]) -> None:
    """Every trial has exactly one run, done, on one of the worker containers."""
    hosts = _worker_hosts(stack)
    for trial_id, runs in _runs(stack, trial_ids).items():
        assert [status for status, _ in runs] == ["done"], (trial_id, runs)
        assert runs[0][1] in hosts, (trial_id, runs, hosts)


def _a_busy_worker(stack: Stack, batch: list[int]) -> str:
    """The host of a worker running one of ``batch`` (waits until one runs)."""
    deadline = time.monotonic() + PATIENCE_S
    while True:
        busy = [host for runs in _runs(stack, batch).values() for status, host in runs if status == "running"]
        if busy:
            return busy[0]
        assert time.monotonic() < deadline, "no trial of the batch started"


def _kill_a_worker_mid_trial(stack: Stack, api: Client, session_id: int, bundle: Path) -> str:
    """Eight trials for two workers; the one running a trial is killed; every trial is still done once."""
    batch = [api.upload(session_id, bundle) for _ in range(8)]
    hosts = _worker_hosts(stack)
    victim = _a_busy_worker(stack, batch)
    subprocess.run(["docker", "kill", hosts[victim]], check=True, capture_output=True)
    killed_at = time.monotonic()
    trials = api.wait_terminal(batch)
    recovered_s = time.monotonic() - killed_at
    assert {t["status"] for t in trials.values()} == {"done"}, trials
    runs = _runs(stack, batch)
    for trial_id, trial_runs in runs.items():
        assert [status for status, _ in trial_runs].count("done") == 1, (trial_id, trial_runs)
    # A trial the victim was running when it died: its run there did not finish, another one did.
    taken_over = [pk for pk, trial_runs in runs.items() if trial_runs[0][1] == victim and trial_runs[0][0] != "done"]
    assert taken_over, runs
    elsewhere = sum(runs[pk][-1][1] != victim for pk in taken_over)
    return (
        f"a worker killed mid-trial: {len(taken_over)} of its trials finished again ({elsewhere} on the other "
        f"worker); all {len(batch)} done {recovered_s:.0f} s after the kill"
    )


def _restart_web_and_db(stack: Stack, api: Client, trial_ids: list[int], keypoints: int) -> None:
    before = {pk: api.get(f"/api/v1/trials/{pk}/").json()["status"] for pk in trial_ids}
    stack.run("restart", "web", "db")
    stack.wait_healthy(("web", "db"))
    assert {pk: api.get(f"/api/v1/trials/{pk}/").json()["status"] for pk in trial_ids} == before
    assert api.get(f"/api/v1/trials/{keypoints}/results/").status_code == 200
    assert _stored_names(stack, trial_ids) <= _bucket_keys(stack)


def test_the_compose_stack_serves_processes_and_recovers(trial_bundle, footage, tmp_path, capsys) -> None:
    stack = Stack()
    mark = [time.monotonic()]

    def step(what: str) -> None:
        with capsys.disabled():
            print(f"\ncompose-test: {what} ({time.monotonic() - mark[0]:.1f} s)", end="")
        mark[0] = time.monotonic()

    try:
        stack.run("build", "--quiet", timeout=3600)
        step("images built")
        stack.run("up", "-d", "--scale", "worker=2", timeout=600)
        stack.wait_healthy(("web", "worker", "beat", "db", "redis", "objects"))
        assert len(stack.containers("worker")) == 2
        step("stack up and healthy (two workers)")
        api = _log_in_and_load_a_page(stack)
        step("logged in; a page and its Plotly script served; a token")
        patient_id, session_id = _a_patients_session(api)
        video_zip = zip_folder(stereo_bundle(footage, tmp_path / "video"), tmp_path / "video.zip")
        keypoints = api.upload(session_id, zip_folder(trial_bundle, tmp_path / "keypoints.zip"))
        video = api.upload(session_id, video_zip)
        trials = api.wait_terminal([keypoints, video])
        assert {pk: t["status"] for pk, t in trials.items()} == {keypoints: "done", video: "done"}, trials
        step("a keypoint and a video bundle uploaded and done")
        _downloads(api, patient_id, keypoints)
        step("result, CSV and C3D downloaded")
        stored = _stored_names(stack, [keypoints, video])
        assert stored, "no trial files recorded"
        assert stored <= _bucket_keys(stack), stored - _bucket_keys(stack)
        _each_ran_once(stack, [keypoints, video])
        step(f"the bucket holds the {len(stored)} trial files; each trial ran once on one worker")
        step(_kill_a_worker_mid_trial(stack, api, session_id, video_zip))
        all_trials = [t["id"] for t in api.get("/api/v1/trials/").json()["results"]]
        _restart_web_and_db(stack, api, all_trials, keypoints)
        step("web and PostgreSQL restarted: every trial, result and file still there")
    finally:
        stack.run("down", "-v", "--remove-orphans", timeout=300)
        with capsys.disabled():
            print(f"\ncompose-test: torn down, volumes included; {time.monotonic() - stack.started:.0f} s in all")
