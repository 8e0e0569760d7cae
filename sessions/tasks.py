"""Celery tasks: estimate one trial; sweep runs whose worker died.

A task takes an id, loads rows, calls the estimation core, stores the result and a status
row: nothing else. Messages are acknowledged late and rejected on worker loss, so a killed
worker's trial goes back to the queue; the sweeper catches what no broker redelivers.
"""

from __future__ import annotations

import logging
import socket
import tempfile
import traceback
from datetime import timedelta
from pathlib import Path

from celery import shared_task
from celery.exceptions import SoftTimeLimitExceeded
from django.conf import settings
from django.utils import timezone

import estimation
from estimation import InputError

from .bundles import machine_calibration, materialize, store_overlays
from .models import EstimationRun, Trial

log = logging.getLogger(__name__)
NEW_UPLOAD_PRIORITY = 0
REPROCESS_PRIORITY = 9


def enqueue(trial: Trial, *, reprocess: bool = False) -> bool:
    """Queue a trial for estimation; re-processing waits behind new uploads."""
    if not trial.queue():
        return False
    process_trial.apply_async((trial.pk,), priority=REPROCESS_PRIORITY if reprocess else NEW_UPLOAD_PRIORITY)
    return True


@shared_task(
    acks_late=True,
    reject_on_worker_lost=True,
    time_limit=settings.ACLPRESS_TASK_TIME_LIMIT_S + 30,
    soft_time_limit=settings.ACLPRESS_TASK_TIME_LIMIT_S,
)
def process_trial(trial_id: int, method: str = "default") -> str:
    trial = Trial.objects.select_related("machine").filter(pk=trial_id).first()
    if trial is None or not trial.claim():
        return "skipped"
    run = EstimationRun.objects.create(
        trial=trial,
        pipeline_version=estimation.__version__,
        method=method,
        host=socket.gethostname(),
        attempt=trial.runs.count() + 1,
    )
    try:
        with tempfile.TemporaryDirectory(prefix=f"aclpress-trial-{trial.pk}-") as tmp:
            bundle = materialize(trial, Path(tmp))
            trial.report_progress(0.2)
            overlays = Path(tmp) / "overlays"
            with machine_calibration(trial.machine) as calibration:
                machine = trial.machine.as_estimation_machine() if trial.machine else None
                regions = (trial.machine.pose_regions or None) if trial.machine else None
                result = estimation.run_trial(
                    bundle,
                    method=method,
                    machine=machine,
                    calibration=calibration,
                    pose_regions=regions,
                    overlay_dir=overlays,
                )
                run.parameters = {"machine": result["machine"], "pose_regions": regions}
            store_overlays(trial, sorted(overlays.glob("*.png")))
    except InputError as exc:
        return _fail(trial, run, str(exc))
    except SoftTimeLimitExceeded:
        return _fail(trial, run, f"estimation took longer than {settings.ACLPRESS_TASK_TIME_LIMIT_S} s and was stopped")
    except Exception:
        log.exception("trial %s run %s failed", trial.pk, run.pk)
        run.log = traceback.format_exc()
        return _fail(
            trial, run, f"an internal error stopped the estimation (run {run.pk}); the log is kept for support"
        )
    run.store_result(result)
    run.status = EstimationRun.DONE
    run.finished_at = timezone.now()
    run.save()
    trial.succeed(run, calibration=_calibration_used(trial))
    return "done"


def _calibration_used(trial: Trial) -> tuple[str, str]:
    """Name and sha256 of the calibration the run read: the bundle's own, else the machine's."""
    own = trial.files.filter(kind="calibration").first()
    if own is not None:
        return own.name, own.sha256
    return Path(trial.machine.calibration.name).name, trial.machine.calibration_sha256


def _fail(trial: Trial, run: EstimationRun, message: str) -> str:
    run.status = EstimationRun.FAILED
    run.error = message
    run.finished_at = timezone.now()
    run.save()
    trial.fail(message)
    return "failed"


@shared_task
def sweep_stale_runs() -> int:
    """Re-queue (or, after the last attempt, fail) trials whose worker stopped reporting.

    A running trial whose row has not changed for ``ACLPRESS_STALE_RUN_S`` lost its worker:
    its open run is closed as failed, and the trial goes back to the queue until it has had
    ``ACLPRESS_MAX_ATTEMPTS`` runs.
    """
    cutoff = timezone.now() - timedelta(seconds=settings.ACLPRESS_STALE_RUN_S)
    swept = 0
    for trial in Trial.objects.filter(status=Trial.RUNNING, modified__lt=cutoff):
        EstimationRun.objects.filter(trial=trial, status=EstimationRun.RUNNING).update(
            status=EstimationRun.FAILED, error="the worker stopped during this run", finished_at=timezone.now()
        )
        if trial.runs.count() >= settings.ACLPRESS_MAX_ATTEMPTS:
            trial.fail(f"estimation stopped {trial.runs.count()} times without finishing; please re-run it later")
        else:
            Trial.objects.filter(pk=trial.pk, status=Trial.RUNNING).update(status=Trial.UPLOADED)
            enqueue(trial, reprocess=True)
        swept += 1
    return swept
