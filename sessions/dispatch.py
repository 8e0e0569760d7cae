"""Sending trials to the workers through an outbox, and the sweeper that recovers what got lost.

The trial row first, its message after the commit.
A trial is marked queued in the database, and only once that is committed is its message handed
to the broker. If the broker is down, the upload still answers 201 with ``queued`` and the row
waits with ``dispatched_at`` empty; the sweeper sends it when the broker is back. Duplicate
messages are harmless: a worker claims a trial atomically, and a second message finds it taken.
"""

from __future__ import annotations

import logging
from datetime import timedelta

from celery import shared_task
from celery.signals import worker_ready
from django.conf import settings
from django.db import transaction
from django.db.models import Q
from django.utils import timezone
from kombu.exceptions import OperationalError

from patients.models import AuditEvent, Machine, MachineFit

from .models import Trial
from .scratch import clean_scratch
from .tasks import fit_machine, process_trial

log = logging.getLogger(__name__)
NEW_UPLOAD_PRIORITY = 0
REPROCESS_PRIORITY = 9
#: A message sent this recently may still be on its way from an on-commit hook: not re-sent yet.
_DISPATCH_GRACE = timedelta(seconds=5)
#: Give up on the broker quickly: the request must answer, and the sweeper retries.
_RETRY_POLICY = {"max_retries": 2, "interval_start": 0, "interval_step": 0.2, "interval_max": 0.5}


def enqueue(trial: Trial, *, reprocess: bool = False, by_person: bool = True) -> bool:
    """Queue a trial for estimation (re-processing waits behind new uploads); ``False`` while it runs."""
    priority = REPROCESS_PRIORITY if reprocess else NEW_UPLOAD_PRIORITY
    if not trial.queue(priority=priority, by_person=by_person):
        return False
    transaction.on_commit(lambda: dispatch(trial.pk, priority))
    return True


def reprocess_machine(machine: Machine, user) -> int:
    """Queue every trial of the machine again, at the re-run priority, and audit it; returns how many
    (running ones wait)."""
    trials = Trial.objects.filter(machine=machine, session__patient__archived_at=None).exclude(status=Trial.UPLOADED)
    with transaction.atomic():
        queued = sum(enqueue(trial, reprocess=True) for trial in trials)
        what = f"machine {machine.pk}: {queued} trials queued again"
        AuditEvent.record_clinic(user, machine.clinic_id, AuditEvent.CHANGE, what)
    return queued


def enqueue_fit(machine: Machine, user, *, here: bool = False) -> MachineFit | None:
    """Queue a new version of the machine's fit, audited; ``None`` while another is queued or running.

    ``here`` runs the fit in the calling process instead of on a worker (``manage.py fit_machines``,
    which ``make demo`` calls with the worker busy on the cohort's trials).
    """
    if MachineFit.pending(machine) is not None:
        return None
    with transaction.atomic():
        fit = MachineFit.start(machine, user)
        AuditEvent.record_clinic(user, machine.clinic_id, AuditEvent.CHANGE, f"machine {machine.pk} fit queued")
    if here:
        fit_machine(fit.pk)
        fit.refresh_from_db()
    else:
        transaction.on_commit(lambda: _send_fit(fit.pk))
    return fit


def _send_fit(fit_id: int) -> None:
    try:
        fit_machine.apply_async((fit_id,), priority=REPROCESS_PRIORITY, retry=True, retry_policy=_RETRY_POLICY)
    except (OperationalError, OSError) as exc:
        MachineFit.objects.filter(pk=fit_id, status=MachineFit.QUEUED).update(
            status=MachineFit.FAILED, error=f"the broker did not take the fit ({exc}); please try again"
        )


def dispatch(trial_id: int, priority: int) -> bool:
    """Hand one queued trial's message to the broker; ``False`` (logged, retried by the sweeper) if it is down."""
    try:
        process_trial.apply_async((trial_id,), priority=priority, retry=True, retry_policy=_RETRY_POLICY)
    except (OperationalError, OSError) as exc:
        log.warning("trial %s stays queued: the broker did not take its message (%s)", trial_id, exc)
        return False
    Trial.objects.filter(pk=trial_id, status=Trial.QUEUED).update(dispatched_at=timezone.now())
    return True


@shared_task
def sweep_stale_runs() -> int:
    """Recover what a dead worker or a lost broker left behind; returns how many trials it touched.

    - A running trial whose heartbeat stopped ``ACLPRESS_STALE_RUN_S`` ago lost its worker: its
      open run is closed as failed, and the trial goes back to the queue, or fails once it has
      started ``ACLPRESS_MAX_ATTEMPTS`` runs since a person last queued it.
    - A queued trial whose message never left (broker down) is sent; one whose message left
      ``ACLPRESS_REDISPATCH_S`` ago and that no worker has claimed is sent again (a broker that
      restarted without persistence lost it).
    - A machine fit queued or running for ``MachineFit.STALE_AFTER`` (30 minutes) is failed: its
      worker or its message was lost, and the machine keeps the fit it had.
    - Scratch folders of dead processes are removed.
    """
    swept = 0
    for trial in Trial.objects.stale():
        trial.close_open_runs()
        if trial.attempts >= settings.ACLPRESS_MAX_ATTEMPTS:
            trial.fail(
                f"estimation stopped {trial.attempts} times without finishing; please re-run it later",
                worker=trial.claimed_by,
            )
        elif Trial.objects.filter(pk=trial.pk, status=Trial.RUNNING, claimed_by=trial.claimed_by).update(
            status=Trial.UPLOADED
        ):
            enqueue(trial, reprocess=True, by_person=False)
        swept += 1
    now = timezone.now()
    waiting = Trial.objects.filter(status=Trial.QUEUED).filter(
        Q(dispatched_at=None, queued_at__lt=now - _DISPATCH_GRACE)
        | Q(dispatched_at=None, queued_at=None)
        | Q(dispatched_at__lt=now - timedelta(seconds=settings.ACLPRESS_REDISPATCH_S))
    )
    for trial_id, priority in waiting.values_list("pk", "priority"):
        swept += dispatch(trial_id, priority)
    swept += MachineFit.fail_abandoned()
    clean_scratch()
    return swept


@worker_ready.connect
def _recover_at_start_up(**_) -> None:
    """A worker that starts (or restarts after a crash) cleans its scratch and runs a sweep at once."""
    clean_scratch()
    sweep_stale_runs.delay()
