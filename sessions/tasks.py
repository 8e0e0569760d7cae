"""The worker's task: estimate one trial (the sweeper that recovers lost ones is in ``dispatch``).

A task takes an id, loads rows, calls the estimation core, stores the result and a status
row: nothing else. While it works, a heartbeat thread says so every ``ACLPRESS_HEARTBEAT_S``.
Messages are acknowledged late and rejected on worker loss, so a killed worker's message comes
back; it takes the trial over at once when the claimant was a process of this host that is gone,
and otherwise once the run's heartbeat is ``ACLPRESS_STALE_RUN_S`` old. The sweeper catches what
no broker redelivers (:func:`sessions.dispatch.sweep_stale_runs`). docs/deployment.md lists each
failure and how it recovers.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
import traceback
from contextlib import contextmanager
from pathlib import Path

from celery import shared_task
from celery.exceptions import SoftTimeLimitExceeded
from django.conf import settings
from django.db import close_old_connections, connection, transaction
from django.utils import timezone

import estimation
from estimation import InputError
from patients.models import MachineFit

from .bundles import bundle_files, machine_calibration, materialize, store_overlays
from .models import EstimationRun, Trial
from .scratch import process_alive, scratch_dir

log = logging.getLogger(__name__)


def _worker_id() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _release_if_claimant_died(trial: Trial) -> None:
    """A trial held by a process of this host that no longer exists is stale now, not in a minute."""
    host, _, pid = trial.claimed_by.rpartition(":")
    if trial.status != Trial.RUNNING or host != socket.gethostname() or not pid.isdigit():
        return
    if not process_alive(int(pid)):
        Trial.objects.filter(pk=trial.pk, status=Trial.RUNNING, claimed_by=trial.claimed_by).update(heartbeat_at=None)


#: How often the heartbeat thread writes the progress pose estimation reported (the bar's refresh).
_PROGRESS_EVERY_S = 2.0


@contextmanager
def _heartbeat(trial: Trial, worker: str):
    """Beat for the trial from a thread while the body runs; yields ``report(fraction)`` for progress.

    Progress comes from pose estimation's own threads; only this thread writes it (with the
    heartbeat), so the run holds one extra database connection, closed at the end.
    """
    stop, latest = threading.Event(), [None]
    tick = min(_PROGRESS_EVERY_S, settings.ACLPRESS_HEARTBEAT_S)

    def beat() -> None:
        last_beat = time.monotonic()
        try:
            while not stop.wait(tick):
                due = time.monotonic() - last_beat >= settings.ACLPRESS_HEARTBEAT_S
                if due or latest[0] is not None:
                    try:
                        trial.beat(worker, progress=latest[0])
                        last_beat, latest[0] = time.monotonic(), None
                    except Exception:  # a database hiccup must not end the run: the next beat retries
                        log.warning("trial %s: heartbeat failed", trial.pk, exc_info=True)
        finally:
            connection.close()

    def report(fraction: float) -> None:
        latest[0] = fraction

    thread = threading.Thread(target=beat, name=f"heartbeat-trial-{trial.pk}", daemon=True)
    thread.start()
    try:
        yield report
    finally:
        stop.set()
        thread.join()


@shared_task(
    acks_late=True,
    reject_on_worker_lost=True,
    time_limit=settings.ACLPRESS_TASK_TIME_LIMIT_S + 30,
    soft_time_limit=settings.ACLPRESS_TASK_TIME_LIMIT_S,
)
def process_trial(trial_id: int, method: str = "default") -> str:
    close_old_connections()  # the connection lives across tasks (CELERY_DB_REUSE_MAX): drop it if broken or old
    # Every round trip to the database counts: on a busy host each waits for the database's turn
    # on a core. One read of the trial with what the run needs, one claim, one run row.
    trial = Trial.objects.select_related("machine__adopted_fit", "session__patient").filter(pk=trial_id).first()
    if trial is None:
        return "skipped"
    worker = _worker_id()
    # Twice: a claim can lose to the UPDATE of a process killed while it waited on the row, which
    # PostgreSQL still commits; the trial then reads "running" under a dead process of this host.
    for _ in range(2):
        _release_if_claimant_died(trial)
        taken_over = trial.status == Trial.RUNNING
        if trial.claim(worker):
            break
        trial.refresh_from_db(fields=["status", "claimed_by", "heartbeat_at", "attempts"])
    else:
        return "skipped"
    trial.status, trial.claimed_by, trial.attempts = Trial.RUNNING, worker, trial.attempts + 1  # what claim() set
    if taken_over:
        trial.close_open_runs()  # a queued trial has none: the sweeper closed them when it re-queued
    run = EstimationRun.objects.create(
        trial=trial,
        pipeline_version=estimation.__version__,
        method=method,
        host=socket.gethostname(),
        attempt=trial.attempts,
    )
    with _heartbeat(trial, worker) as report:
        return _estimate(trial, run, method, worker, report)


def _estimate(trial: Trial, run: EstimationRun, method: str, worker: str, report) -> str:
    started = time.perf_counter()
    try:
        with scratch_dir("trial") as tmp:
            files = bundle_files(trial)
            bundle = materialize(trial, Path(tmp), files)
            report(0.2)  # the heartbeat thread writes it if the run lasts
            materialized = time.perf_counter()
            overlays = Path(tmp) / "overlays"
            with machine_calibration(trial.machine) as calibration:
                machine = trial.machine.as_estimation_machine() if trial.machine else None
                regions = (trial.machine.pose_regions or None) if trial.machine else None
                # The adopted fit, never fitted on this patient's own instrumented trials.
                fit, fields = trial.machine.fit_for(trial.session.patient_id) if trial.machine else (None, None)
                result = estimation.run_trial(
                    bundle,
                    method=method,
                    machine=machine,
                    calibration=calibration,
                    pose_regions=regions,
                    overlay_dir=overlays,
                    # Pose estimation is most of a video trial's time: it moves the bar from 0.2 to 0.9.
                    progress=lambda fraction: report(0.2 + 0.7 * fraction),
                    fit=fields if method == "default" else None,
                )
                run.machine_fit = fit if method == "default" else None
                # Where a run's time goes (``manage.py bench_worker`` sums these over a cohort).
                timings = {"materialize": materialized - started, "estimate": time.perf_counter() - materialized}
                run.parameters = {"machine": result["machine"], "pose_regions": regions, "timings_s": timings}
            store_overlays(trial, sorted(overlays.glob("*.png")))
    except InputError as exc:
        return _fail(trial, run, str(exc), worker)
    except SoftTimeLimitExceeded:
        message = f"estimation took longer than {settings.ACLPRESS_TASK_TIME_LIMIT_S} s and was stopped"
        return _fail(trial, run, message, worker)
    except Exception:
        log.exception("trial %s run %s failed", trial.pk, run.pk)
        run.log = traceback.format_exc()
        message = f"an internal error stopped the estimation (run {run.pk}); the log is kept for support"
        return _fail(trial, run, message, worker)
    run.store_result(result)
    return _finish(trial, run, worker, EstimationRun.DONE, calibration=_calibration_used(trial, files))


def _finish(
    trial: Trial,
    run: EstimationRun,
    worker: str,
    outcome: str,
    message: str = "",
    calibration: tuple[str, str] = ("", ""),
) -> str:
    """The run's outcome and the trial's, in one transaction: a process killed in between leaves neither.

    Only the worker that holds the trial may finish it; a run taken over as stale while it still
    worked is recorded as failed, and the trial keeps the other run's outcome.
    """
    run.status, run.error, run.finished_at = outcome, message, timezone.now()
    with transaction.atomic():
        run.save()
        if outcome == EstimationRun.DONE:
            held = trial.succeed(run, worker=worker, calibration=calibration)
        else:
            held = trial.fail(message, worker=worker)
        if not held:
            EstimationRun.objects.filter(pk=run.pk).update(
                status=EstimationRun.FAILED, error="taken over by another worker before it finished"
            )
            return "superseded"
    return "done" if outcome == EstimationRun.DONE else "failed"


def _calibration_used(trial: Trial, files: list) -> tuple[str, str]:
    """Name and sha256 of the calibration the run read: the bundle's own, else the machine's."""
    own = next((f for f in files if f.kind == "calibration"), None)
    if own is not None:
        return own.name, own.sha256
    return Path(trial.machine.calibration.name).name, trial.machine.calibration_sha256


def _fail(trial: Trial, run: EstimationRun, message: str, worker: str) -> str:
    return _finish(trial, run, worker, EstimationRun.FAILED, message)


def _calibration_trial(trial: Trial, entered: estimation.Machine) -> estimation.CalibrationTrial:
    """One instrumented trial estimated with the machine's entered parameters (what a fit starts from)."""
    with scratch_dir("fit") as tmp, machine_calibration(trial.machine) as calibration:
        data = estimation.load_bundle(
            materialize(trial, Path(tmp)),
            machine=entered,
            calibration=calibration,
            pose_regions=trial.machine.pose_regions or None,
        )
        kinematics = estimation.estimate_kinematics(data, method="default")
        measured = estimation.measure(kinematics, data)
    return estimation.CalibrationTrial(str(trial.pk), str(trial.session.patient_id), data, kinematics, measured)


@shared_task(time_limit=settings.ACLPRESS_TASK_TIME_LIMIT_S * 10)
def fit_machine(fit_id: int) -> str:
    """Fit a machine from its clinic's instrumented trials (:func:`estimation.calibrate_machine`) and store it.

    A trial whose files no longer read is left out and named in the fit's log; an internal
    error fails the fit with its traceback in the log, and the machine keeps its adopted fit.
    """
    if not MachineFit.objects.filter(pk=fit_id, status=MachineFit.QUEUED).update(status=MachineFit.RUNNING):
        return "skipped"
    fit = MachineFit.objects.select_related("machine").get(pk=fit_id)
    entered = fit.machine.as_estimation_machine()
    trials = Trial.objects.instrumented().filter(machine=fit.machine, session__patient__archived_at=None)
    samples, notes = [], []
    try:
        for trial in trials.select_related("session", "machine").order_by("pk"):
            try:
                samples.append(_calibration_trial(trial, entered))
            except InputError as exc:
                notes.append(f"trial {trial.pk} left out: {exc}")
        fit.record(estimation.calibrate_machine(samples), trial_ids=[int(s.key) for s in samples], log="\n".join(notes))
    except Exception:
        log.exception("machine fit %s failed", fit_id)
        message = "an internal error stopped the fit; the log is kept for support"
        MachineFit.objects.filter(pk=fit_id).update(
            status=MachineFit.FAILED, error=message, log=traceback.format_exc(), finished_at=timezone.now()
        )
        return "failed"
    return "done"
