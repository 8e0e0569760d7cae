"""The worker's task: failures end in an actionable sentence, re-runs keep old results, stale runs are swept."""

from __future__ import annotations

import hashlib
import json
import shutil
from datetime import timedelta
from pathlib import Path
from unittest import mock

import cv2
import numpy as np
import pytest
from django.core.management import call_command
from django.test import override_settings
from django.utils import timezone

from estimation import InputError
from patients.models import Clinic, Patient
from sessions.bundles import import_path
from sessions.models import EstimationRun, Session, Trial
from sessions.tasks import process_trial, sweep_stale_runs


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
    assert stored_trial.claim() is True
    assert stored_trial.claim() is False
    assert process_trial(stored_trial.pk) == "skipped"  # a second delivery while it runs
    assert EstimationRun.objects.count() == 0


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
def test_the_sweeper_requeues_a_trial_whose_worker_died_then_gives_up(stored_trial) -> None:
    def die_mid_run() -> None:
        stored_trial.queue()
        stored_trial.claim()
        EstimationRun.objects.create(trial=stored_trial, pipeline_version="x")
        Trial.objects.filter(pk=stored_trial.pk).update(modified=timezone.now() - timedelta(minutes=5))

    die_mid_run()
    with mock.patch("sessions.tasks.process_trial.apply_async") as send:
        assert sweep_stale_runs() == 1
    stored_trial.refresh_from_db()
    assert stored_trial.status == Trial.QUEUED and send.call_args.kwargs["priority"] == 9
    assert EstimationRun.objects.get().status == EstimationRun.FAILED
    die_mid_run()
    with mock.patch("sessions.tasks.process_trial.apply_async") as send:
        assert sweep_stale_runs() == 1
    stored_trial.refresh_from_db()
    assert stored_trial.status == Trial.FAILED and "2 times" in stored_trial.error
    send.assert_not_called()


def test_the_sweeper_leaves_fresh_runs_alone(stored_trial) -> None:
    stored_trial.claim()
    assert sweep_stale_runs() == 0


def test_import_cohort_creates_patients_sessions_and_trials(db, small_cohort, tmp_path) -> None:
    cohort = tmp_path / "cohort"
    for rel in ("P01/week01/left_50", "P01/week02/right_30"):
        shutil.copytree(small_cohort / rel, cohort / rel)
    doc = json.loads((small_cohort / "cohort.json").read_text())
    doc["patients"] = [p for p in doc["patients"] if p["id"] == "P01"]
    (cohort / "cohort.json").write_text(json.dumps(doc))
    call_command("add_clinic_user", "Import clinic", "therapist", password="long-enough-1")
    with mock.patch("sessions.tasks.process_trial.apply_async") as send:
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
