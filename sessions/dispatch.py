"""Sending trials to the workers through an outbox: the trial row first, its message after the commit.

A trial is marked queued in the database, and only once that is committed is its message handed
to the broker. If the broker is down, the upload still answers 201 with ``queued`` and the row
waits with ``dispatched_at`` empty; the sweeper sends it when the broker is back. Duplicate
messages are harmless: a worker claims a trial atomically, and a second message finds it taken.
"""

from __future__ import annotations

import logging

from celery import current_app
from django.db import transaction
from django.utils import timezone
from kombu.exceptions import OperationalError

from .models import Trial

log = logging.getLogger(__name__)
NEW_UPLOAD_PRIORITY = 0
REPROCESS_PRIORITY = 9
#: Give up on the broker quickly: the request must answer, and the sweeper retries.
_RETRY_POLICY = {"max_retries": 2, "interval_start": 0, "interval_step": 0.2, "interval_max": 0.5}


def enqueue(trial: Trial, *, reprocess: bool = False, by_person: bool = True) -> bool:
    """Queue a trial for estimation (re-processing waits behind new uploads); ``False`` while it runs."""
    priority = REPROCESS_PRIORITY if reprocess else NEW_UPLOAD_PRIORITY
    if not trial.queue(priority=priority, by_person=by_person):
        return False
    transaction.on_commit(lambda: dispatch(trial.pk, priority))
    return True


def dispatch(trial_id: int, priority: int) -> bool:
    """Hand one queued trial's message to the broker; ``False`` (logged, retried by the sweeper) if it is down."""
    task = current_app.tasks["sessions.tasks.process_trial"]
    try:
        task.apply_async((trial_id,), priority=priority, retry=True, retry_policy=_RETRY_POLICY)
    except (OperationalError, OSError) as exc:
        log.warning("trial %s stays queued: the broker did not take its message (%s)", trial_id, exc)
        return False
    Trial.objects.filter(pk=trial_id, status=Trial.QUEUED).update(dispatched_at=timezone.now())
    return True
