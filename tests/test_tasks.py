"""The worker's task: failures end in an actionable sentence, re-runs keep old results, stale runs are swept."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import socket
import subprocess
import time
from datetime import timedelta
from pathlib import Path
from unittest import mock

import cv2
import numpy as np
import pytest
from django.core.management import call_command
from django.test import override_settings
from django.utils import timezone
from kombu.exceptions import OperationalError

from estimation import InputError
from patients.models import Clinic, Patient
from sessions.bundles import import_path
from sessions.dispatch import dispatch, enqueue, sweep_stale_runs
from sessions.models import EstimationRun, Session, Trial
from sessions.scratch import clean_scratch, scratch_dir
from sessions.tasks import process_trial


@pytest.fixture()
def stored_trial(clinic_world, trial_bundle) -> Trial:
    trial = import_path(clinic_world["session_a"], trial_bundle, machine=clinic_world["machine_a"])
    trial.queue()
    return trial


def test_it_estimates_a_queued_trial(stored_trial) -> None:
    assert process_trial(stored_trial.pk) == "done"
    stored_trial.refresh_from_db()
    assert stored_trial.status == Trial.DONE and stored_trial.processed_at is not None
    assert stored_trial.current_run.result["format"] == "aclpress-result/1"


def test_two_workers_never_process_the_same_trial(stored_trial) -> None:
    assert stored_trial.claim("elsewhere:1") is True
    assert stored_trial.claim("elsewhere:2") is False
    assert process_trial(stored_trial.pk) == "skipped"  # a second delivery while it runs
    assert EstimationRun.objects.count() == 0


def test_a_redelivered_message_takes_over_from_a_dead_local_process(stored_trial) -> None:
    """Regression: a message redelivered after its child was killed was skipped, the trial stuck running."""
    dead = subprocess.Popen(["true"])
    dead.wait()
    assert stored_trial.claim(f"{socket.gethostname()}:{dead.pid}")
    EstimationRun.objects.create(trial=stored_trial, pipeline_version="x")  # the dead process's open run
    assert process_trial(stored_trial.pk) == "done"
    stored_trial.refresh_from_db()
    assert stored_trial.status == Trial.DONE and stored_trial.attempts == 2
    assert sorted(EstimationRun.objects.values_list("status", flat=True)) == ["done", "failed"]


def test_a_run_taken_over_as_stale_does_not_finish_the_trial_twice(stored_trial) -> None:
    stored_trial.claim("slow-host:1")
    Trial.objects.filter(pk=stored_trial.pk).update(heartbeat_at=timezone.now() - timedelta(hours=1))
    assert process_trial(stored_trial.pk) == "done"  # the takeover
    first = Trial.objects.get(pk=stored_trial.pk).current_run
    late = EstimationRun.objects.create(trial=stored_trial, pipeline_version="x")
    assert stored_trial.succeed(late, worker="slow-host:1", calibration=("c", "s")) is False
    assert Trial.objects.get(pk=stored_trial.pk).current_run == first


class _Killed(BaseException):
    """Stands for a SIGKILL: nothing after it runs, no handler catches it."""


def test_a_run_is_never_left_done_without_its_trial(stored_trial) -> None:
    """Regression (the fault harness): killed between writing the run and the trial, a run read done twice."""
    with mock.patch.object(Trial, "succeed", side_effect=_Killed), pytest.raises(_Killed):
        process_trial(stored_trial.pk)
    # The run stays open (the takeover closes it as failed); it never reads done beside a trial that is not.
    assert list(EstimationRun.objects.values_list("status", flat=True)) == ["running"]
    assert Trial.objects.get(pk=stored_trial.pk).status == Trial.RUNNING


@pytest.mark.django_db(transaction=True)  # the heartbeat thread writes on its own connection
@override_settings(ACLPRESS_HEARTBEAT_S=1)
def test_a_long_run_keeps_beating(stored_trial) -> None:
    beats = []

    def slow_estimate(*args, **kwargs):
        before = Trial.objects.get(pk=stored_trial.pk).heartbeat_at
        time.sleep(2.5)
        beats.append((before, Trial.objects.get(pk=stored_trial.pk).heartbeat_at))
        raise InputError("stop here", file="x")

    with mock.patch("sessions.tasks.estimation.run_trial", side_effect=slow_estimate):
        process_trial(stored_trial.pk)
    ((before, after),) = beats
    assert (after - before).total_seconds() >= 1.0  # at least one beat from the thread while the body slept


def test_a_rerun_replaces_results_only_when_it_succeeds(stored_trial) -> None:
    process_trial(stored_trial.pk)
    stored_trial.refresh_from_db()
    first = stored_trial.current_run
    stored_trial.files.filter(kind="keypoints").delete()  # the next run will find its keypoints gone
    stored_trial.queue()
    assert process_trial(stored_trial.pk) == "failed"
    stored_trial.refresh_from_db()
    assert stored_trial.status == Trial.FAILED
    assert "keypoints.csv: is named in trial.json but not in the bundle" in stored_trial.error
    assert stored_trial.current_run == first and first.result is not None


def test_an_unexpected_error_fails_the_trial_without_a_traceback(stored_trial) -> None:
    with mock.patch("sessions.tasks.estimation.run_trial", side_effect=RuntimeError("boom")):
        assert process_trial(stored_trial.pk) == "failed"
    stored_trial.refresh_from_db()
    run = EstimationRun.objects.get()
    assert "internal error" in stored_trial.error and "Traceback" not in stored_trial.error
    assert "RuntimeError: boom" in run.log


def test_a_video_trial_of_the_wrong_size_fails_with_what_to_do(clinic_world, trial_bundle, tmp_path) -> None:
    # The worker runs pose estimation on a video-only trial; these frames do not fit the calibration.
    bundle = tmp_path / "video"
    shutil.copytree(trial_bundle, bundle)
    (bundle / "keypoints.csv").unlink()
    doc = json.loads((bundle / "trial.json").read_text())
    doc.pop("keypoints")
    doc["stereo_video"] = "stereo.avi"
    (bundle / "trial.json").write_text(json.dumps(doc))
    _write_video(bundle / "stereo.avi")
    trial = import_path(clinic_world["session_a"], bundle)
    trial.queue()
    assert process_trial(trial.pk) == "failed"
    trial.refresh_from_db()
    assert "stereo.avi: frames are 32x32 per view but the calibration is for 1280x720" in trial.error


def _write_video(path: Path) -> None:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 8.0, (64, 32))
    for k in range(5):
        writer.write(np.full((32, 64, 3), 40 * k, dtype=np.uint8))
    writer.release()


def test_an_unreadable_video_is_refused_at_upload(clinic_world, trial_bundle, tmp_path) -> None:
    bundle = tmp_path / "badvideo"
    shutil.copytree(trial_bundle, bundle)
    doc = json.loads((bundle / "trial.json").read_text())
    doc["stereo_video"] = "stereo.mp4"
    (bundle / "trial.json").write_text(json.dumps(doc))
    (bundle / "stereo.mp4").write_bytes(b"not a video at all")
    with pytest.raises(InputError, match="stereo.mp4: is not a video that OpenCV can read"):
        import_path(clinic_world["session_a"], bundle)
    assert Trial.objects.count() == 0


@override_settings(ACLPRESS_STALE_RUN_S=60, ACLPRESS_MAX_ATTEMPTS=2)
def test_the_sweeper_requeues_a_trial_whose_worker_died_then_gives_up(
    stored_trial, django_capture_on_commit_callbacks
) -> None:
    def die_mid_run() -> None:
        stored_trial.claim("gone-host:1")
        EstimationRun.objects.create(trial=stored_trial, pipeline_version="x")
        Trial.objects.filter(pk=stored_trial.pk).update(heartbeat_at=timezone.now() - timedelta(seconds=61))

    die_mid_run()
    with (
        mock.patch("sessions.tasks.process_trial.apply_async") as send,
        django_capture_on_commit_callbacks(execute=True),
    ):
        assert sweep_stale_runs() == 1
    stored_trial.refresh_from_db()
    assert stored_trial.status == Trial.QUEUED and send.call_args.kwargs["priority"] == 9
    assert stored_trial.dispatched_at is not None
    assert EstimationRun.objects.get().status == EstimationRun.FAILED
    die_mid_run()
    with mock.patch("sessions.tasks.process_trial.apply_async") as send:
        assert sweep_stale_runs() == 1
    stored_trial.refresh_from_db()
    assert stored_trial.status == Trial.FAILED and "2 times" in stored_trial.error
    send.assert_not_called()


@override_settings(ACLPRESS_MAX_ATTEMPTS=1)
def test_attempts_count_per_stall_not_per_run_ever(stored_trial) -> None:
    """Regression: ``ACLPRESS_MAX_ATTEMPTS`` counted every run ever, so a trial re-run twice could not stall once."""
    for _ in range(3):
        assert process_trial(stored_trial.pk) == "done"
        stored_trial.queue()
    assert stored_trial.claim("gone-host:1")
    assert Trial.objects.get(pk=stored_trial.pk).attempts == 1


def test_the_sweeper_leaves_fresh_runs_alone(stored_trial) -> None:
    stored_trial.claim("busy-host:1")
    assert sweep_stale_runs() == 0


@override_settings(ACLPRESS_REDISPATCH_S=300)
def test_the_sweeper_sends_queued_trials_whose_message_never_left_or_was_lost(stored_trial) -> None:
    long_ago = timezone.now() - timedelta(minutes=10)
    Trial.objects.filter(pk=stored_trial.pk).update(queued_at=long_ago, dispatched_at=None)
    with mock.patch("sessions.tasks.process_trial.apply_async") as send:
        assert sweep_stale_runs() == 1  # the broker was down at upload
        assert sweep_stale_runs() == 0  # sent: nothing to do until the redispatch interval passes
        Trial.objects.filter(pk=stored_trial.pk).update(dispatched_at=long_ago)
        assert sweep_stale_runs() == 1  # sent 10 minutes ago and never claimed: the broker lost it
    assert send.call_count == 2


def test_an_upload_while_the_broker_is_down_stays_queued_for_the_sweeper(clinic_world, trial_bundle) -> None:
    trial = import_path(clinic_world["session_a"], trial_bundle)
    with mock.patch("sessions.tasks.process_trial.apply_async", side_effect=OperationalError("connection refused")):
        assert enqueue(trial) is True
        assert dispatch(trial.pk, 0) is False
    trial.refresh_from_db()
    assert trial.status == Trial.QUEUED and trial.dispatched_at is None


def test_scratch_folders_of_dead_processes_are_removed(settings, tmp_path) -> None:
    settings.ACLPRESS_SCRATCH_DIR = tmp_path
    settings.FILE_UPLOAD_TEMP_DIR = str(tmp_path / "uploads")
    (tmp_path / "uploads").mkdir()
    dead = subprocess.Popen(["true"])
    dead.wait()
    (tmp_path / f"aclpress-trial-{dead.pid}-abc").mkdir()
    orphan, live = tmp_path / "uploads" / "tmp1.upload.zip", tmp_path / "uploads" / "tmp2.upload.zip"
    orphan.write_bytes(b"x")
    live.write_bytes(b"x")
    two_hours_ago = time.time() - 7200
    os.utime(orphan, (two_hours_ago, two_hours_ago))
    with scratch_dir("upload") as mine:
        assert clean_scratch() == 2
        assert Path(mine).is_dir() and live.exists() and not orphan.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["uploads"]


def test_import_cohort_creates_patients_sessions_and_trials(
    db, small_cohort, tmp_path, django_capture_on_commit_callbacks
) -> None:
    cohort = tmp_path / "cohort"
    for rel in ("P01/week01/left_50", "P01/week02/right_30"):
        shutil.copytree(small_cohort / rel, cohort / rel)
    doc = json.loads((small_cohort / "cohort.json").read_text())
    doc["patients"] = [p for p in doc["patients"] if p["id"] == "P01"]
    (cohort / "cohort.json").write_text(json.dumps(doc))
    call_command("add_clinic_user", "Import clinic", "therapist", password="long-enough-1")
    with (
        mock.patch("sessions.tasks.process_trial.apply_async") as send,
        django_capture_on_commit_callbacks(execute=True),
    ):
        call_command("import_cohort", "Import clinic", str(cohort))
    clinic = Clinic.objects.get(name="Import clinic")
    patient = Patient.objects.get(clinic=clinic, code="P01")
    assert sorted(Session.objects.filter(patient=patient).values_list("week", flat=True)) == [1, 2]
    assert Trial.objects.filter(session__patient=patient, status=Trial.QUEUED).count() == 2
    assert send.call_count == 2


def test_a_bundle_without_calibration_uses_the_machines_and_records_it(clinic_world, trial_bundle, tmp_path) -> None:
    machine = clinic_world["machine_a"]
    data = (trial_bundle / "calibration.conf").read_bytes()
    machine.set_calibration("wall-camera.conf", data)
    machine.save()
    bundle = tmp_path / "nocal"
    shutil.copytree(trial_bundle, bundle)
    (bundle / "calibration.conf").unlink()
    doc = json.loads((bundle / "trial.json").read_text())
    doc.pop("calibration")
    (bundle / "trial.json").write_text(json.dumps(doc))
    trial = import_path(clinic_world["session_a"], bundle, machine=machine)
    trial.queue()
    assert process_trial(trial.pk) == "done"
    trial.refresh_from_db()
    assert trial.calibration_sha256 == hashlib.sha256(data).hexdigest() == machine.calibration_sha256
    assert "wall-camera" in trial.calibration_name  # the stored name, as the storage made it unique


def test_a_bundle_without_calibration_is_refused_when_the_machine_has_none(clinic_world, trial_bundle, tmp_path):
    bundle = tmp_path / "nocal"
    shutil.copytree(trial_bundle, bundle)
    doc = json.loads((bundle / "trial.json").read_text())
    doc.pop("calibration")
    (bundle / "trial.json").write_text(json.dumps(doc))
    with pytest.raises(InputError, match="trial.json: calibration: names no calibration and the machine has none"):
        import_path(clinic_world["session_a"], bundle, machine=clinic_world["machine_a"])
