"""``manage.py bench_worker``: trials per second through a real Celery worker, and where the time goes.

It generates a synthetic cohort of keypoint bundles, imports it into a throwaway clinic, starts
``celery worker`` (prefork, ``--concurrency``) on this settings' database and broker, queues every
trial at once and waits for the last. It prints trials per second (first message to last result),
and per trial the worker's time split into materialising the files, the estimation core, and the
rest (claiming, the run rows, storing the result), from each run's ``timings_s`` and timestamps.
Run it on PostgreSQL and Redis (``DATABASE_URL``, ``CELERY_BROKER_URL``) for the figures in
``docs/deployment.md``; the clinic is deleted afterwards.
"""

from __future__ import annotations

import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from django.conf import settings
from django.core.management import call_command
from django.core.management.base import BaseCommand, CommandError
from django.db import connection, transaction

from patients.models import Clinic
from sessions.dispatch import enqueue
from sessions.models import EstimationRun, Trial
from synth import CohortSpec, generate_cohort

ROOT = Path(settings.BASE_DIR)


def _start_worker(concurrency: int, log: Path) -> subprocess.Popen:
    command = [sys.executable, "-m", "celery", "-A", "aclpress_web", "worker", "--pool", "prefork"]
    command += ["--concurrency", str(concurrency), "-l", "info", "--without-gossip", "--without-mingle"]
    process = subprocess.Popen(
        [*command, "--without-heartbeat"],
        cwd=ROOT,
        stdout=open(log, "wb"),
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    return process


def _wait_ready(process: subprocess.Popen, log: Path) -> None:
    """Wait for the worker's "ready." line (logged at info level once it consumes)."""
    deadline = time.monotonic() + 120
    while b"ready." not in log.read_bytes():
        if process.poll() is not None or time.monotonic() > deadline:
            raise CommandError(f"the worker did not start:\n{log.read_text()}")
        time.sleep(0.1)


class Command(BaseCommand):
    help = "Measure the worker's throughput on a synthetic cohort of keypoint bundles (real worker and broker)."

    def add_arguments(self, parser):
        parser.add_argument("--tests", type=int, default=505, help="trials in the cohort (505: the paper's)")
        parser.add_argument("--concurrency", type=int, default=2)
        parser.add_argument("--seed", type=int, default=2018)

    def handle(self, tests, concurrency, seed, **options):
        if connection.vendor == "sqlite":
            self.stderr.write("note: SQLite serialises writers; set DATABASE_URL to PostgreSQL for the real figure")
        with tempfile.TemporaryDirectory(prefix="aclpress-bench-worker-") as tmp:
            folder = Path(tmp) / "cohort"
            generate_cohort(folder, seed=seed, spec=CohortSpec(target_tests=tests))
            name = f"bench-worker-{os.getpid()}"
            clinic = Clinic.objects.create(name=name)
            try:
                self._bench(clinic, folder, Path(tmp) / "worker.log", concurrency)
            finally:
                clinic.delete()

    def _bench(self, clinic: Clinic, folder: Path, log: Path, concurrency: int) -> None:
        started = time.perf_counter()
        call_command("import_cohort", clinic.name, str(folder), "--no-queue", stdout=open(os.devnull, "w"))
        trials = list(Trial.objects.filter(session__patient__clinic=clinic))
        self.stdout.write(f"imported {len(trials)} trials in {time.perf_counter() - started:.1f} s")
        worker = _start_worker(concurrency, log)
        try:
            _wait_ready(worker, log)
            time.sleep(1.0)  # the pool's processes finish importing
            t0 = time.perf_counter()
            with transaction.atomic():
                for trial in trials:
                    enqueue(trial)
            # Polled by clinic, not by a list of ids: a 500-id query every tick would load the database itself.
            ours = Trial.objects.filter(session__patient__clinic=clinic)
            while ours.filter(status__in=[Trial.QUEUED, Trial.RUNNING]).exists():
                time.sleep(0.2)
            elapsed = time.perf_counter() - t0
        finally:
            os.killpg(worker.pid, signal.SIGTERM)
            worker.wait(timeout=60)
        self._report(trials, elapsed, concurrency)

    def _report(self, trials: list[Trial], elapsed: float, concurrency: int) -> None:
        runs = EstimationRun.objects.filter(trial__in=trials, status=EstimationRun.DONE)
        done = runs.count()
        failed = Trial.objects.filter(pk__in=[t.pk for t in trials], status=Trial.FAILED).count()
        rows = list(runs.values_list("parameters", "started_at", "finished_at"))
        materialize = statistics.mean(p["timings_s"]["materialize"] for p, _, _ in rows)
        estimate = statistics.mean(p["timings_s"]["estimate"] for p, _, _ in rows)
        run_wall = statistics.mean((end - start).total_seconds() for _, start, end in rows)
        per_process = elapsed * concurrency / max(done, 1)
        self.stdout.write(f"{done} done, {failed} failed in {elapsed:.1f} s on {concurrency} processes")
        self.stdout.write(
            f"throughput: {done / elapsed:.1f} trials/s ({per_process * 1000:.0f} ms per trial per process)"
        )
        self.stdout.write(
            f"per trial: materialise {materialize * 1000:.1f} ms, estimation core {estimate * 1000:.1f} ms, "
            f"run row to stored result {run_wall * 1000:.1f} ms, "
            f"outside the run (claim, broker, task) {(per_process - run_wall) * 1000:.1f} ms"
        )
