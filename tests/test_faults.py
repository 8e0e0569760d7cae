"""The fault harness: kill real workers and a real Redis mid-trial; nothing is lost, stuck or done twice.

PostgreSQL (the integration pass's), a Redis this test starts on its own port (without
persistence, so a restart loses what it held), and real Celery workers with an embedded beat,
each in its own process group. Rounds of faults, each while a trial is running:

- kill -9 of a pool process, of the worker's main process, and of its whole process group;
- a broker restart that loses the queued messages;
- the broker down while a trial is uploaded (in a separate process, as a web request would be).

After the last fault every trial must be done within two minutes. A worker whose main process exits
(Celery can, when Redis restarts under it) is started again, as the deployment's supervisor does
(``restart: unless-stopped``); the counts and the restarts are printed.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sessions.bundles import import_path
from sessions.models import EstimationRun, Trial
from tests.workers import ROOT, Worker, worker_env

pytestmark = [pytest.mark.integration, pytest.mark.django_db(transaction=True)]
RECOVERY_S = 120
#: Short timings, so a stale run is noticed in seconds (production: 10 s beats, 60 s stale).
TIMINGS = {
    "ACLPRESS_HEARTBEAT_S": "1",
    "ACLPRESS_STALE_RUN_S": "4",
    "ACLPRESS_SWEEP_EVERY_S": "1",
    "ACLPRESS_REDISPATCH_S": "6",
    "ACLPRESS_MAX_ATTEMPTS": "10",
}


class Redis:
    """A redis-server on a free port, with nothing kept on disk."""

    def __init__(self, folder: Path) -> None:
        with socket.socket() as probe:
            probe.bind(("127.0.0.1", 0))
            self.port = probe.getsockname()[1]
        self.folder, self.process = folder, None

    @property
    def url(self) -> str:
        return f"redis://127.0.0.1:{self.port}/0"

    def start(self) -> None:
        self.process = subprocess.Popen(
            [
                "redis-server",
                "--port",
                str(self.port),
                "--bind",
                "127.0.0.1",
                "--save",
                "",
                "--appendonly",
                "no",
                "--dir",
                str(self.folder),
            ],
            stdout=subprocess.DEVNULL,
        )
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            with socket.socket() as probe:
                if probe.connect_ex(("127.0.0.1", self.port)) == 0:
                    return
            time.sleep(0.1)
        raise AssertionError("redis-server did not start")

    def stop(self) -> None:
        self.process.kill()
        self.process.wait()


def _wait_until_running(seconds: float = 30) -> None:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if Trial.objects.filter(status=Trial.RUNNING).exists():
            return
        time.sleep(0.01)
    raise AssertionError("no trial started running")


def _upload_while_broker_down(bundle: Path, session_id: int, broker: str) -> None:
    """What a web request does (store, then enqueue), in a process whose broker is down."""
    code = (
        "import django; django.setup()\n"
        "from pathlib import Path\n"
        "from sessions.bundles import import_path\nfrom sessions.dispatch import enqueue\n"
        "from sessions.models import Session\n"
        f"trial = import_path(Session.objects.get(pk={session_id}), Path({str(bundle)!r}))\n"
        "assert enqueue(trial)\n"
    )
    env = worker_env(broker, DJANGO_SETTINGS_MODULE="aclpress_web.settings", **TIMINGS)
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


def test_no_trial_is_lost_stuck_or_done_twice_under_faults(clinic_world, trial_bundle, tmp_path, capsys) -> None:
    redis = Redis(tmp_path)
    redis.start()
    worker = Worker(redis.url, tmp_path, concurrency=2, beat=True, **TIMINGS)
    session = clinic_world["session_a"]

    def queue_batch(count: int) -> None:
        for _ in range(count):
            import_path(session, trial_bundle).queue()  # dispatched by the worker's sweeps

    faults, restarts = [], 0
    try:
        queue_batch(12)
        worker.start()
        for _round in range(2):
            _wait_until_running()
            os.kill(worker.children()[0], signal.SIGKILL)
            faults.append("kill -9 pool process")
            _wait_until_running()
            os.kill(worker.process.pid, signal.SIGKILL)
            faults.append("kill -9 main process")
            worker.process.wait()
            queue_batch(6)
            worker.start()
            _wait_until_running()
            worker.kill_group()
            faults.append("kill -9 process group")
            queue_batch(6)
            worker.start()
        queue_batch(10)
        time.sleep(1)  # the sweeps hand these to the broker, which then loses them
        redis.stop()
        redis.start()
        faults.append("broker restart without persistence")
        redis.stop()
        _upload_while_broker_down(trial_bundle, session.pk, redis.url)
        faults.append("broker down during an upload")
        redis.start()
        last_fault = time.monotonic()
        while time.monotonic() - last_fault < RECOVERY_S:
            if not Trial.objects.exclude(status=Trial.DONE).exists():
                break
            if worker.process.poll() is not None:  # exited on the broker restart: a supervisor restarts it
                worker.start()
                restarts += 1
            time.sleep(0.5)
        recovered_s = time.monotonic() - last_fault
    finally:
        worker.kill_every_group()
        redis.stop()
    trials = Trial.objects.count()
    done = Trial.objects.filter(status=Trial.DONE).count()
    stuck = Trial.objects.filter(status__in=[Trial.QUEUED, Trial.RUNNING]).count()
    lost = trials - done - stuck
    twice = sum(1 for trial in Trial.objects.all() if trial.runs.filter(status=EstimationRun.DONE).count() > 1)
    with capsys.disabled():
        print(
            f"\nfault harness: {len(faults)} faults, {trials} trials: {done} done, {lost} lost, {stuck} stuck, "
            f"{twice} done twice; all done {recovered_s:.1f} s after the last fault; "
            f"{restarts} supervisor restarts of a worker that exited"
        )
        # A flake seen once (2026-12-21: one trial lost after a supervisor restart) could not be
        # read afterwards: the test database is gone. Each trial not done says how it ended.
        for trial in Trial.objects.exclude(status=Trial.DONE):
            runs = [(r.attempt, r.status, r.error[:200]) for r in trial.runs.order_by("pk")]
            print(f"trial {trial.pk}: {trial.status}, attempts {trial.attempts}, {trial.error[:200]!r}, runs {runs}")
    assert (lost, stuck, twice) == (0, 0, 0)
    assert recovered_s < RECOVERY_S


def _all_done_after(fault_at: float, worker: Worker, limit_s: float) -> tuple[float, int]:
    """Seconds from ``fault_at`` until every trial is done, and the supervisor restarts it took."""
    restarts = 0
    while time.monotonic() - fault_at < limit_s:
        if not Trial.objects.exclude(status=Trial.DONE).exists():
            return time.monotonic() - fault_at, restarts
        if worker.process.poll() is not None:  # as `restart: unless-stopped` does
            worker.start()
            restarts += 1
        time.sleep(0.2)
    return float("inf"), restarts


@pytest.mark.slow
def test_recovery_times_with_the_production_timings(clinic_world, trial_bundle, tmp_path, capsys) -> None:
    """Benchmark (``make bench-faults``): each fault, with the settings' own timings, and the time to recover.

    No timing is overridden: heartbeats, the stale interval, the sweep and the re-send are what a
    deployment runs with. Each round queues trials, waits until one runs, injects the fault, and
    times until every trial is done. The figures are printed (docs/deployment.md gives them).
    """
    redis = Redis(tmp_path)
    redis.start()
    worker = Worker(redis.url, tmp_path, concurrency=2, beat=True)
    session = clinic_world["session_a"]
    times: dict[str, float] = {}
    try:
        worker.start()
        for fault in ("kill -9 pool process", "kill -9 main process", "kill -9 process group", "broker restart"):
            for _ in range(8):
                import_path(session, trial_bundle).queue()
            _wait_until_running(60)
            if fault == "kill -9 pool process":
                os.kill(worker.children()[0], signal.SIGKILL)
            elif fault == "kill -9 main process":
                os.kill(worker.process.pid, signal.SIGKILL)
                worker.process.wait()
                worker.start()  # the supervisor
            elif fault == "kill -9 process group":
                worker.kill_group()
                worker.start()
            else:
                redis.stop()
                redis.start()
            fault_at = time.monotonic()
            times[fault], _ = _all_done_after(fault_at, worker, limit_s=300)
    finally:
        worker.kill_every_group()
        redis.stop()
    with capsys.disabled():
        print("\nrecovery with the production timings (all trials done after the fault):")
        for fault, seconds in times.items():
            print(f"  {fault:24s} {seconds:6.1f} s")
    twice = sum(1 for trial in Trial.objects.all() if trial.runs.filter(status=EstimationRun.DONE).count() > 1)
    assert twice == 0
    assert all(seconds < float("inf") for seconds in times.values()), times
