"""Shared fixtures: an analytic stereo rig and one seeded synthetic cohort per test session."""

from __future__ import annotations

import datetime
import math
import os
import zipfile
from pathlib import Path

import numpy as np
import pytest
from django.contrib.auth import get_user_model
from rest_framework.test import APIClient

from estimation.io.calibration import Camera
from estimation.pose import ModelStore
from patients.models import Clinic, Machine, Membership, Patient
from sessions.bundles import import_path
from sessions.models import Session, Trial
from sessions.tasks import process_trial
from synth import CohortSpec, generate_cohort


def make_rig(*, yaw_deg: float = 0.0, baseline_m: float = 0.12, distortion: bool = True) -> list[Camera]:
    """A ZED-like pair (left camera = world frame), optionally yawed right camera."""
    k = np.array([[700.0, 0.0, 640.0], [0.0, 700.0, 360.0], [0.0, 0.0, 1.0]])
    dist = np.array([-0.17, 0.028, 0.0004, -0.0002, 0.0]) if distortion else np.zeros(5)
    yaw = math.radians(yaw_deg)
    rot = np.array([[math.cos(yaw), 0, math.sin(yaw)], [0, 1, 0], [-math.sin(yaw), 0, math.cos(yaw)]])
    centre = np.array([baseline_m, 0.0, 0.0])
    return [
        Camera("left", k, dist, np.eye(3), np.zeros(3), (1280, 720)),
        Camera("right", k.copy(), dist, rot, -rot @ centre, (1280, 720)),
    ]


@pytest.fixture(scope="session")
def small_cohort(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The `--small` synthetic cohort (seed 11), written once per session."""
    folder = tmp_path_factory.mktemp("cohort")
    generate_cohort(folder, seed=11, spec=CohortSpec.small())
    return folder


@pytest.fixture(scope="session")
def trial_bundle(tmp_path_factory: pytest.TempPathFactory, small_cohort: Path) -> Path:
    """One synthetic trial bundle folder (P01, week 1, left leg, 50 % body weight)."""
    return small_cohort / "P01" / "week01" / "left_50"


def zip_folder(folder: Path, target: Path) -> Path:
    with zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as archive:
        for path in sorted(folder.rglob("*")):
            if path.is_file():
                archive.write(path, path.relative_to(folder).as_posix())
    return target


@pytest.fixture()
def clinic_world(db):
    """Personas: an owner and a colleague in clinic A, an outsider in clinic B, with one patient each."""
    users = get_user_model().objects
    a, b = Clinic.objects.create(name="Clinic A"), Clinic.objects.create(name="Clinic B")
    owner = users.create_user("owner", password="owner-pass-1")
    colleague = users.create_user("colleague", password="colleague-pass-1")
    outsider = users.create_user("outsider", password="outsider-pass-1")
    Membership.objects.create(user=owner, clinic=a, role=Membership.ADMIN)
    Membership.objects.create(user=colleague, clinic=a)
    Membership.objects.create(user=outsider, clinic=b)
    machine_a = Machine.objects.create(clinic=a, name="MD-122")
    a.adopt_if_first(machine_a)
    patient_a = Patient.objects.create(clinic=a, code="P01", group="aclr", involved_leg="left", mass_kg=78.1)
    patient_b = Patient.objects.create(clinic=b, code="B01", group="aclr", involved_leg="right", mass_kg=70.0)
    session_a = Session.objects.create(patient=patient_a, date=datetime.date(2026, 1, 5), week=1)
    session_b = Session.objects.create(patient=patient_b, date=datetime.date(2026, 1, 5), week=1)

    def client(user=None) -> APIClient:
        c = APIClient()
        if user is not None:
            c.force_authenticate(user)
        return c

    return {
        "clinic_a": a,
        "clinic_b": b,
        "owner": owner,
        "colleague": colleague,
        "outsider": outsider,
        "machine_a": machine_a,
        "patient_a": patient_a,
        "patient_b": patient_b,
        "session_a": session_a,
        "session_b": session_b,
        "client": client,
    }


FOOTAGE = Path(os.environ.get("ACLPRESS_FOOTAGE", Path.home() / ".cache" / "aclpress" / "wheels"))
SPORTS2D = FOOTAGE / "sports2d-0.8.34-py3-none-any.whl"
POSE2SIM = FOOTAGE / "pose2sim-0.10.49-py3-none-any.whl"


@pytest.fixture(scope="module")
def footage(tmp_path_factory: pytest.TempPathFactory) -> Path:
    missing = [w.name for w in (SPORTS2D, POSE2SIM) if not w.is_file()]
    if missing:
        pytest.fail(f"test footage missing ({', '.join(missing)} in {FOOTAGE}): run `make footage`")
    folder = tmp_path_factory.mktemp("footage")
    with zipfile.ZipFile(SPORTS2D) as wheel:
        (folder / "demo.mp4").write_bytes(wheel.read("Sports2D/Demo/demo.mp4"))
    with zipfile.ZipFile(POSE2SIM) as wheel:
        for k in range(1, 5):
            (folder / f"cam0{k}.mp4").write_bytes(wheel.read(f"Pose2Sim/Demo_SinglePerson/videos/cam0{k}.mp4"))
        (folder / "Calib.qca.txt").write_bytes(wheel.read("Pose2Sim/Demo_SinglePerson/calibration/Calib.qca.txt"))
    return folder


@pytest.fixture(scope="module")
def models() -> ModelStore:
    return ModelStore()


def _process(session: Session, bundle, machine) -> Trial:
    trial = import_path(session, bundle, machine=machine)
    trial.queue()
    process_trial(trial.pk)
    trial.refresh_from_db()
    assert trial.status == Trial.DONE, trial.error
    return trial


@pytest.fixture()
def two_weeks(clinic_world, small_cohort) -> dict[str, Trial]:
    """P01's first two weeks with both legs at 50 % body weight, processed by the worker's task (left1, right2...)."""
    weeks = [
        w for w in sorted((small_cohort / "P01").iterdir()) if (w / "left_50").is_dir() and (w / "right_50").is_dir()
    ]
    trials = {}
    for number, folder in enumerate(weeks[:2], start=1):
        session = clinic_world["session_a"] if number == 1 else None
        if session is None:
            session = Session.objects.create(patient=clinic_world["patient_a"], date=datetime.date(2026, 1, 12), week=2)
        for leg in ("left", "right"):
            trials[f"{leg}{number}"] = _process(session, folder / f"{leg}_50", clinic_world["machine_a"])
    return trials
