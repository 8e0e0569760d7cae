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

from estimation import run_cohort
from patients.models import Clinic, MachineFit
from sessions.dispatch import enqueue, enqueue_fit, reprocess_machine
from sessions.models import EstimationRun, Trial
from sessions.progress import cohort_summary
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


def _wait_for(done, timeout_s: float = 1800.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not done():
        if time.monotonic() > deadline:
            raise CommandError(f"the worker did not finish within {timeout_s:.0f} s")
        time.sleep(0.2)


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
        parser.add_argument("--family", choices=["tuning", "held_out"], default="tuning")
        parser.add_argument(
            "--fit",
            action="store_true",
            help="then fit the machine, re-process with it, and compare the cohort summary with the command line's",
        )

    def handle(self, tests, concurrency, seed, family, fit, **options):
        if connection.vendor == "sqlite":
            self.stderr.write("note: SQLite serialises writers; set DATABASE_URL to PostgreSQL for the real figure")
        with tempfile.TemporaryDirectory(prefix="aclpress-bench-worker-") as tmp:
            folder = Path(tmp) / "cohort"
            generate_cohort(folder, seed=seed, spec=CohortSpec(target_tests=tests), family=family)
            name = f"bench-worker-{os.getpid()}"
            clinic = Clinic.objects.create(name=name)
            try:
                self._bench(clinic, folder, Path(tmp) / "worker.log", concurrency, fit)
            finally:
                clinic.delete()

    def _bench(self, clinic: Clinic, folder: Path, log: Path, concurrency: int, fit: bool) -> None:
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
            _wait_for(lambda: not ours.filter(status__in=[Trial.QUEUED, Trial.RUNNING]).exists())
            elapsed = time.perf_counter() - t0
            self._report(trials, elapsed, concurrency)
            if fit:
                self._fit_and_compare(clinic, folder, ours)
        finally:
            os.killpg(worker.pid, signal.SIGTERM)
            worker.wait(timeout=60)

    def _fit_and_compare(self, clinic: Clinic, folder: Path, ours) -> None:
        """Issue 13's check: the platform with its adopted fit against ``python -m estimation cohort``."""
        entered = cohort_summary([clinic.pk])
        clinic.refresh_from_db()
        machine = clinic.machine_for()
        with transaction.atomic():
            version = enqueue_fit(machine, None)
        started = time.perf_counter()
        _wait_for(lambda: MachineFit.objects.get(pk=version.pk).status in (MachineFit.DONE, MachineFit.FAILED))
        version.refresh_from_db()
        self.stdout.write(
            f"fit v{version.version}: {version.status} in {time.perf_counter() - started:.1f} s, "
            f"held-out force NRMSE {version.nrmse_entered:.4f} entered, {version.nrmse_fitted:.4f} fitted, "
            f"adopted: {version.adopted}"
        )
        reprocess_machine(machine, None)
        _wait_for(lambda: not ours.filter(status__in=[Trial.QUEUED, Trial.RUNNING]).exists())
        fitted, command_line = cohort_summary([clinic.pk]), run_cohort(folder)
        self.stdout.write(f"{'':34}{'entered':>9}{'fitted':>9}{'command line':>14}")
        for key in command_line["table1"]:
            row = (entered["table1"][key], fitted["table1"][key], command_line["table1"][key])
            self.stdout.write(f"{key:34}" + "".join(f"{v:>9.2f}" if v is not None else f"{'-':>9}" for v in row))
        for key in ("reps_normalized", "peak_force_normalized"):
            for side in ("estimated", "measured"):
                row = [doc["trends"][key][side]["increase_pct"] for doc in (entered, fitted, command_line)]
                self.stdout.write(f"{key + ' ' + side + ' (pp)':34}" + "".join(f"{v:>9.2f}" for v in row))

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
