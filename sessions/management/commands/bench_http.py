"""``manage.py bench_http``: pages and progress calls through gunicorn under concurrent clients, closed loop.

It builds (or reuses) ``bench_pages``' clinic, starts gunicorn on 127.0.0.1 with this project's
production settings (DEBUG off), logs one session in, and runs ``--clients`` threads for
``--seconds``: each requests, in turn, a random patient's page, that patient's progress endpoint
and the patient list, and sends the next request when the answer has arrived. It prints
requests per second and the median and 95th-percentile latency, per kind and overall.
"""

from __future__ import annotations

import http.client
import os
import random
import socket
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

from django.conf import settings
from django.contrib.auth import BACKEND_SESSION_KEY, HASH_SESSION_KEY, SESSION_KEY
from django.contrib.sessions.backends.db import SessionStore
from django.core.management.base import BaseCommand, CommandError

from patients.models import Patient

from .bench_pages import bench_clinic

ROOT = Path(__file__).resolve().parents[3]


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _session_cookie(user) -> str:
    """A logged-in session, as the login form would leave it (without the lock-out's bookkeeping)."""
    store = SessionStore()
    store[SESSION_KEY] = str(user.pk)
    store[BACKEND_SESSION_KEY] = "django.contrib.auth.backends.ModelBackend"
    store[HASH_SESSION_KEY] = user.get_session_auth_hash()
    store.create()
    return f"{settings.SESSION_COOKIE_NAME}={store.session_key}"


def _wait_for(port: int, server: subprocess.Popen, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if server.poll() is not None:
            raise CommandError(f"gunicorn stopped (exit {server.returncode})")
        try:
            connection = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
            connection.request("GET", "/healthz")
            if connection.getresponse().status == 200:
                return
        except OSError:
            time.sleep(0.3)
    raise CommandError("gunicorn did not answer /healthz in time")


class Command(BaseCommand):
    help = "Benchmark: patient pages, progress calls and the list through gunicorn, with concurrent clients."

    def add_arguments(self, parser):
        parser.add_argument("--patients", type=int, default=1000)
        parser.add_argument("--clients", type=int, default=20)
        parser.add_argument("--seconds", type=float, default=30.0)
        parser.add_argument("--workers", type=int, default=3, help="gunicorn sync workers")
        parser.add_argument("--warm-up", type=float, default=5.0, help="seconds run first and not counted")
        parser.add_argument(
            "--pool", type=int, default=None, help="patients the clients choose among (default: all of them)"
        )

    def handle(self, patients, clients, seconds, workers, warm_up, pool, **options):
        clinic, user = bench_clinic(patients)
        ids = list(Patient.objects.filter(clinic=clinic).order_by("pk").values_list("pk", flat=True))[:pool]
        cookie = _session_cookie(user)
        port = _free_port()
        # Production settings but plain HTTP on the loopback, and this process's key (the session is signed with it).
        env = dict(os.environ, DEBUG="0", ALLOWED_HOSTS="127.0.0.1", ACLPRESS_HTTPS="0", SECRET_KEY=settings.SECRET_KEY)
        command = [sys.executable, "-m", "gunicorn", "aclpress_web.wsgi", "-b", f"127.0.0.1:{port}", "-w", str(workers)]
        server = subprocess.Popen(command, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        try:
            _wait_for(port, server)
            latencies = self._run(port, cookie, ids, clients, warm_up, seconds)
        finally:
            server.terminate()
            server.wait(timeout=30)
        self._report(latencies, seconds, clients, workers, len(ids))

    def _run(self, port, cookie, ids, clients, warm_up, seconds) -> dict[str, list[float]]:
        latencies: dict[str, list[float]] = {"patient page": [], "progress": [], "patient list": []}
        failures: list[str] = []
        start = time.monotonic()
        counting, stop = start + warm_up, start + warm_up + seconds
        lock = threading.Lock()

        def client(seed: int) -> None:
            rng = random.Random(seed)
            connection = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
            headers = {"Cookie": cookie, "Host": "127.0.0.1", "Accept-Encoding": "gzip"}
            while time.monotonic() < stop:
                patient = rng.choice(ids)
                for kind, path in (
                    ("patient page", f"/patients/{patient}/"),
                    ("progress", f"/api/v1/patients/{patient}/progress/"),
                    ("patient list", "/"),
                ):
                    sent = time.monotonic()
                    connection.request("GET", path, headers=headers)
                    response = connection.getresponse()
                    response.read()
                    done = time.monotonic()
                    if response.status != 200:
                        failures.append(f"{path}: {response.status}")
                    if counting <= sent and done <= stop:
                        with lock:
                            latencies[kind].append(1000.0 * (done - sent))

        threads = [threading.Thread(target=client, args=(k,)) for k in range(clients)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
        if failures:
            raise CommandError(f"{len(failures)} requests failed, e.g. {failures[:3]}")
        return latencies

    def _report(self, latencies, seconds, clients, workers, patients) -> None:
        every = [ms for values in latencies.values() for ms in values]
        self.stdout.write(
            f"gunicorn {workers} sync workers, {clients} clients, {seconds:g} s, among {patients} patients"
        )
        for kind, values in (*latencies.items(), ("all", every)):
            if not values:
                continue
            p95 = statistics.quantiles(values, n=20)[-1] if len(values) > 1 else values[0]
            self.stdout.write(
                f"{kind:13s} {len(values) / seconds:6.1f} requests/s  p50 {statistics.median(values):6.1f} ms  "
                f"p95 {p95:6.1f} ms  (targets: 100 requests/s in all, p95 under 200 ms)"
            )
