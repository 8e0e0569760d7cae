"""The real stack: PostgreSQL, Redis and a Celery worker process.

`make test` runs these in a second pass with DATABASE_URL and CELERY_BROKER_URL pointing at
the machine's PostgreSQL and Redis (`.ci/run` starts them when they are down). Run alone
without them, they fail and say what is missing: they are never skipped.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import psycopg
import pytest
import redis
from django.conf import settings
from django.db import connection

from sessions.bundles import import_path
from sessions.models import Trial
from sessions.tasks import process_trial
from tests.conftest import zip_folder
from tests.workers import Worker

pytestmark = [pytest.mark.integration, pytest.mark.django_db(transaction=True)]


@pytest.fixture(scope="module", autouse=True)
def real_services() -> None:
    engine = settings.DATABASES["default"]["ENGINE"]
    broker = settings.CELERY_BROKER_URL
    if "postgresql" not in engine or not broker.startswith("redis://"):
        pytest.fail(
            "integration tests need DATABASE_URL=postgres://... and CELERY_BROKER_URL=redis://...; "
            f"got {engine} and {broker} (run them with `make test`)"
        )
    redis.Redis.from_url(broker).flushdb()


@pytest.fixture()
def worker(tmp_path: Path):
    """A real worker process on the test database, stopped (or killed) after the test."""
    started = Worker(settings.CELERY_BROKER_URL, tmp_path)
    yield started.start()
    started.stop()


def _wait_for(trial_id: int, status: str, seconds: float = 60.0) -> Trial:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        trial = Trial.objects.get(pk=trial_id)
        if trial.status == status:
            return trial
        time.sleep(0.2)
    raise AssertionError(f"trial {trial_id} is {trial.status} ({trial.error}), not {status}, after {seconds} s")


def test_an_upload_is_processed_by_a_real_worker(worker, clinic_world, trial_bundle, tmp_path) -> None:
    client = clinic_world["client"](clinic_world["owner"])
    with open(zip_folder(trial_bundle, tmp_path / "b.zip"), "rb") as handle:
        response = client.post(
            "/api/v1/trials/", {"session": clinic_world["session_a"].pk, "bundle": handle}, format="multipart"
        )
    assert response.status_code == 201, response.content
    trial = _wait_for(response.json()["id"], Trial.DONE)
    result = client.get(f"/api/v1/trials/{trial.pk}/results/").json()
    assert result["reps"]["estimated"] == result["reps"]["measured"] > 5
    assert trial.current_run.host  # the worker recorded where it ran


def test_a_worker_killed_during_a_task_leaves_the_trial_requeued(worker, clinic_world, trial_bundle) -> None:
    trial = import_path(clinic_world["session_a"], trial_bundle, machine=clinic_world["machine_a"])
    trial.queue()
    db = settings.DATABASES["default"]
    # Hold the trial's row so the worker blocks inside the task, on its claim.
    with psycopg.connect(
        host=db["HOST"], port=db["PORT"], user=db["USER"], dbname=connection.settings_dict["NAME"]
    ) as lock:
        lock.execute("SELECT id FROM rehab_sessions_trial WHERE id = %s FOR UPDATE", [trial.pk])
        process_trial.apply_async((trial.pk,), priority=0)
        time.sleep(3)
        children = subprocess.run(["pgrep", "-P", str(worker.pid)], capture_output=True, text=True).stdout.split()
        assert children, "the worker has no pool process"
        for pid in children:
            os.kill(int(pid), signal.SIGKILL)
        time.sleep(1)
        lock.rollback()
    # The dead process's claim still commits once the lock goes (PostgreSQL only notices the
    # closed socket afterwards), so the trial reads "running" with nobody on it. The redelivered
    # message (acks_late + reject_on_worker_lost) sees that the claimant was a process of this
    # host that no longer exists, and takes the trial over at once: no sweeper needed.
    done = _wait_for(trial.pk, Trial.DONE, seconds=60)
    assert done.runs.filter(status="done").count() == 1
    assert worker.poll() is None, "the worker itself stays up"
