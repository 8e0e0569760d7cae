"""The upload page's one drop: a zip, trial.json with its files, or a calibration with the camera's files."""

from __future__ import annotations

import datetime
import json
from pathlib import Path

import pytest
from django.core.files.uploadedfile import SimpleUploadedFile
from django.test import Client

from estimation import InputError
from sessions.drop import classify_drop, session_for_date
from sessions.models import Session, Trial
from tests.conftest import zip_folder


def _owner(clinic_world) -> Client:
    client = Client()
    client.force_login(clinic_world["owner"])
    return client


def _files(folder: Path, *names: str) -> list:
    return [open(folder / name, "rb") for name in names]


def _drop(client: Client, patient, date: str, files: list, **fields):
    try:
        return client.post("/upload/", {"patient": patient.pk, "date": date, "files": files, **fields})
    finally:
        for handle in files:
            handle.close()


def test_it_takes_a_zip_and_finds_the_programme_week_from_the_date(clinic_world, trial_bundle, tmp_path) -> None:
    """Week 1 is 5 Jan 2026 (the clinic world's session): 19 Jan, 14 days on, is week 3."""
    patient = clinic_world["patient_a"]
    archive = zip_folder(trial_bundle, tmp_path / "visit.zip")
    response = _drop(_owner(clinic_world), patient, "2026-01-19", [open(archive, "rb")])
    trial = Trial.objects.get()
    assert response.status_code == 302 and response["Location"] == f"/trials/{trial.pk}/"
    assert (trial.session.week, trial.session.date.isoformat()) == (3, "2026-01-19")
    assert (trial.leg, trial.load_fraction_bw) == ("left", 0.5)  # from the bundle's trial.json


def test_it_matches_files_to_the_names_trial_json_gives(clinic_world, trial_bundle) -> None:
    names = ("trial.json", "calibration.conf", "keypoints.csv", "encoder.csv", "force_plate.csv")
    response = _drop(_owner(clinic_world), clinic_world["patient_a"], "2026-01-05", _files(trial_bundle, *names))
    assert response.status_code == 302
    trial = Trial.objects.get()
    assert trial.session == clinic_world["session_a"]  # the session of that date
    assert {f.name for f in trial.files.all()} >= set(names)


def test_it_writes_trial_json_for_files_without_one_from_the_leg_and_load_chosen(clinic_world, trial_bundle) -> None:
    names = ("calibration.conf", "keypoints.csv", "encoder.csv", "force_plate.csv")
    owner, patient = _owner(clinic_world), clinic_world["patient_a"]
    missing = _drop(owner, patient, "2026-01-12", _files(trial_bundle, *names))
    assert "choose the leg tested" in missing.content.decode()
    assert Trial.objects.count() == 0 and not Session.objects.filter(week=2).exists()  # nothing half-made
    response = _drop(owner, patient, "2026-01-12", _files(trial_bundle, *names), leg="right", load="0.3")
    assert response.status_code == 302
    trial = Trial.objects.get()
    assert (trial.leg, trial.load_fraction_bw, trial.session.week) == ("right", 0.3, 2)
    document = json.loads(trial.files.get(name="trial.json").file.read())
    # The patient's 78.1 kg at 30 % body weight: 23.4 kg on the stack.
    assert document["patient_mass_kg"] == 78.1 and document["weight_mass_kg"] == pytest.approx(23.43, abs=0.05)


def test_it_names_what_it_cannot_take(clinic_world, trial_bundle, tmp_path) -> None:
    owner, patient = _owner(clinic_world), clinic_world["patient_a"]
    archive = zip_folder(trial_bundle, tmp_path / "visit.zip")
    both = _drop(owner, patient, "2026-01-12", [open(archive, "rb"), open(trial_bundle / "encoder.csv", "rb")])
    assert "a bundle zip goes alone" in both.content.decode()
    early = _drop(owner, patient, "2025-12-29", [open(archive, "rb")])
    assert "2025-12-29 is before the programme" in early.content.decode()
    assert Trial.objects.count() == 0


def test_the_drop_classifies_videos_by_their_names() -> None:
    calibration = SimpleUploadedFile("zed.conf", b"[LEFT_CAM_HD]")
    views = [SimpleUploadedFile(n, b"v") for n in ("cam-right.mp4", "cam-left.mp4")]
    bundle, files = classify_drop([calibration, *views], leg="left", load=0.5, mass_kg=None)
    doc = json.loads(files["trial_json"].read())
    assert bundle is None and doc["views"] == {"left": "cam-left.mp4", "right": "cam-right.mp4"}
    assert "weight_mass_kg" not in doc  # no body mass known: the bundle's validator says what is missing
    with pytest.raises(InputError, match="not a video, calibration or trial table: notes.docx"):
        classify_drop([calibration, SimpleUploadedFile("notes.docx", b"x")], leg="left", load=0.5, mass_kg=70.0)


def test_a_date_past_the_programme_is_refused(clinic_world) -> None:
    # Week 1 on 5 Jan 2026; 11 Jan 2027 is 53 weeks on: week 54, past the 52 a programme may have.
    with pytest.raises(InputError, match="programme week 54, after week 52"):
        session_for_date(clinic_world["patient_a"], datetime.date(2027, 1, 11))
