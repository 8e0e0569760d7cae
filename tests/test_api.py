"""REST API: clinic scoping (another clinic's objects answer 404), uploads, processing, results."""

from __future__ import annotations

import json
import shutil
import zipfile
from pathlib import Path
from unittest import mock

import pytest
from django.test import override_settings

from aclpress_web.celery import app as celery_app
from sessions.models import EstimationRun, Trial, TrialFile
from tests.conftest import zip_folder


@pytest.fixture()
def eager():
    """Tasks run inside the request (the integration tests use a real worker).

    The test's own transaction never commits, so on-commit hooks (the outbox's dispatch) run
    at once here, as they do in a real request's autocommit.
    """
    celery_app.conf.task_always_eager = True
    with mock.patch("sessions.dispatch.transaction.on_commit", lambda hook, **_: hook()):
        yield
    celery_app.conf.task_always_eager = False


def _upload(client, session, bundle_zip: Path):
    with open(bundle_zip, "rb") as handle:
        return client.post("/api/v1/trials/", {"session": session.pk, "bundle": handle}, format="multipart")


def test_it_answers_401_without_credentials(clinic_world) -> None:
    for path in ("/api/v1/patients/", "/api/v1/sessions/", "/api/v1/trials/", "/api/v1/clinics/"):
        assert clinic_world["client"]().get(path).status_code == 401


def test_it_lists_only_the_callers_clinic(clinic_world) -> None:
    owner = clinic_world["client"](clinic_world["owner"])
    codes = [p["code"] for p in owner.get("/api/v1/patients/").json()["results"]]
    assert codes == ["P01"]
    assert [c["name"] for c in owner.get("/api/v1/clinics/").json()["results"]] == ["Clinic A"]


@pytest.mark.parametrize("who", ["owner", "colleague"])
def test_clinic_members_see_the_clinics_patient(clinic_world, who: str) -> None:
    client = clinic_world["client"](clinic_world[who])
    assert client.get(f"/api/v1/patients/{clinic_world['patient_a'].pk}/").status_code == 200


def test_an_outsider_gets_404_for_every_object_of_another_clinic(clinic_world, trial_bundle, tmp_path, eager) -> None:
    owner = clinic_world["client"](clinic_world["owner"])
    assert _upload(owner, clinic_world["session_a"], zip_folder(trial_bundle, tmp_path / "b.zip")).status_code == 201
    trial = Trial.objects.get()
    outsider = clinic_world["client"](clinic_world["outsider"])
    for path in (
        f"/api/v1/patients/{clinic_world['patient_a'].pk}/",
        f"/api/v1/sessions/{clinic_world['session_a'].pk}/",
        f"/api/v1/trials/{trial.pk}/",
        f"/api/v1/trials/{trial.pk}/results/",
        f"/api/v1/machines/{clinic_world['machine_a'].pk}/",
    ):
        assert outsider.get(path).status_code == 404, path
    assert outsider.post(f"/api/v1/trials/{trial.pk}/process/").status_code == 404
    assert outsider.delete(f"/api/v1/patients/{clinic_world['patient_a'].pk}/").status_code == 404
    assert outsider.patch(f"/api/v1/patients/{clinic_world['patient_a'].pk}/", {"mass_kg": 1}).status_code == 404
    # Nor can they attach their upload to another clinic's session.
    response = _upload(outsider, clinic_world["session_a"], zip_folder(trial_bundle, tmp_path / "c.zip"))
    assert response.status_code == 400 and "session" in response.json()["errors"]


def test_it_uploads_processes_and_serves_results(clinic_world, trial_bundle, tmp_path, eager) -> None:
    owner = clinic_world["client"](clinic_world["owner"])
    response = _upload(owner, clinic_world["session_a"], zip_folder(trial_bundle, tmp_path / "b.zip"))
    assert response.status_code == 201, response.content
    trial_id = response.json()["id"]
    detail = owner.get(f"/api/v1/trials/{trial_id}/").json()
    assert detail["status"] == "done" and detail["progress"] == 1.0 and detail["leg"] == "left"
    result = owner.get(f"/api/v1/trials/{trial_id}/results/").json()
    assert result["format"] == "aclpress-result/1"
    assert result["reps"]["estimated"] == result["reps"]["measured"]
    run = EstimationRun.objects.get()
    assert run.status == "done" and run.reps_estimated == result["reps"]["estimated"]
    assert {f.kind for f in TrialFile.objects.filter(trial_id=trial_id)} >= {
        "trial_json",
        "calibration",
        "keypoints",
        "encoder",
        "force_plate",
    }
    listed = owner.get(f"/api/v1/trials/?session={clinic_world['session_a'].pk}&status=done").json()
    assert listed["count"] == 1


def test_it_accepts_single_files_named_by_trial_json(clinic_world, trial_bundle, eager) -> None:
    owner = clinic_world["client"](clinic_world["owner"])
    names = {
        "trial_json": "trial.json",
        "calibration": "calibration.conf",
        "keypoints": "keypoints.csv",
        "encoder": "encoder.csv",
        "force_plate": "force_plate.csv",
    }
    handles = {k: open(trial_bundle / v, "rb") for k, v in names.items()}
    try:
        response = owner.post(
            "/api/v1/trials/", {"session": clinic_world["session_a"].pk, **handles}, format="multipart"
        )
    finally:
        for handle in handles.values():
            handle.close()
    assert response.status_code == 201, response.content
    assert response.json()["status"] == "done"


def test_a_bad_file_answers_400_naming_it_and_stores_nothing(clinic_world, trial_bundle, tmp_path) -> None:
    bad = tmp_path / "bad"
    shutil.copytree(trial_bundle, bad)
    lines = (bad / "encoder.csv").read_text().splitlines()
    lines[88], lines[89] = lines[89], lines[88]
    (bad / "encoder.csv").write_text("\n".join(lines))
    owner = clinic_world["client"](clinic_world["owner"])
    response = _upload(owner, clinic_world["session_a"], zip_folder(bad, tmp_path / "bad.zip"))
    assert response.status_code == 400
    assert "encoder.csv row 89: time_s: time goes backwards" in json.dumps(response.json())
    assert Trial.objects.count() == 0 and TrialFile.objects.count() == 0


def test_a_zip_that_leaves_the_bundle_is_refused(clinic_world, tmp_path) -> None:
    archive = tmp_path / "evil.zip"
    with zipfile.ZipFile(archive, "w") as zf:
        zf.writestr("trial.json", "{}")
        zf.writestr("../../etc/passwd", "x")
    owner = clinic_world["client"](clinic_world["owner"])
    response = _upload(owner, clinic_world["session_a"], archive)
    assert response.status_code == 400 and "leaves the bundle" in json.dumps(response.json())
    assert Trial.objects.count() == 0


def test_results_answer_409_until_done(clinic_world, trial_bundle, tmp_path) -> None:
    owner = clinic_world["client"](clinic_world["owner"])
    celery_app.conf.task_always_eager = False
    with mock.patch("sessions.tasks.process_trial.apply_async"):
        response = _upload(owner, clinic_world["session_a"], zip_folder(trial_bundle, tmp_path / "b.zip"))
    assert response.json()["status"] == "queued"
    assert owner.get(f"/api/v1/trials/{response.json()['id']}/results/").status_code == 409


def test_it_creates_patients_in_the_callers_only_clinic(clinic_world) -> None:
    owner = clinic_world["client"](clinic_world["owner"])
    created = owner.post("/api/v1/patients/", {"code": "P02", "group": "aclr", "involved_leg": "right"})
    assert created.status_code == 201 and created.json()["clinic"] == clinic_world["clinic_a"].pk
    duplicate = owner.post("/api/v1/patients/", {"code": "P02", "group": "control"})
    assert duplicate.status_code == 400 and "code" in duplicate.json()["errors"]
    foreign = owner.post("/api/v1/patients/", {"code": "X", "group": "control", "clinic": clinic_world["clinic_b"].pk})
    assert foreign.status_code == 400 and "clinic" in foreign.json()["errors"]
    no_leg = owner.post("/api/v1/patients/", {"code": "P03", "group": "aclr"})
    assert no_leg.status_code == 400 and "involved_leg" in no_leg.json()["errors"]


def test_it_issues_tokens(clinic_world) -> None:
    client = clinic_world["client"]()
    token = client.post("/api/v1/auth/token/", {"username": "owner", "password": "owner-pass-1"}).json()["token"]
    client.credentials(HTTP_AUTHORIZATION=f"Token {token}")
    assert client.get("/api/v1/patients/").status_code == 200
    assert (
        clinic_world["client"]().post("/api/v1/auth/token/", {"username": "owner", "password": "x"}).status_code == 400
    )


def test_the_openapi_schema_is_served(clinic_world) -> None:
    response = clinic_world["client"](clinic_world["owner"]).get("/api/schema/")
    assert response.status_code == 200 and b"/api/v1/trials/" in response.content


@override_settings(ACLPRESS_MAX_TABLE_BYTES=150_000)
def test_a_table_over_its_limit_is_refused_before_extraction(clinic_world, trial_bundle, tmp_path) -> None:
    """The keypoints CSV (176 kB) exceeds the table limit; its header is checked before a byte is unpacked."""
    owner = clinic_world["client"](clinic_world["owner"])
    response = _upload(owner, clinic_world["session_a"], zip_folder(trial_bundle, tmp_path / "visit-3.zip"))
    assert response.status_code == 400
    assert response.json()["errors"] == {"keypoints.csv": ["keypoints.csv: is larger than its 146 kB limit"]}
    assert Trial.objects.count() == 0


def test_a_member_that_trial_json_does_not_name_is_refused(clinic_world, trial_bundle, tmp_path) -> None:
    """Regression: an unnamed 1.5 GB ``extra.bin`` was stored as an ``other`` file."""
    bundle = tmp_path / "bundle"
    shutil.copytree(trial_bundle, bundle)
    (bundle / "extra.bin").write_bytes(b"\0" * 1000)
    (bundle / ".DS_Store").write_bytes(b"finder")  # what a Mac adds on its own is skipped, not refused
    owner = clinic_world["client"](clinic_world["owner"])
    response = _upload(owner, clinic_world["session_a"], zip_folder(bundle, tmp_path / "visit-3.zip"))
    assert response.status_code == 400
    message = response.json()["errors"]["visit-3.zip"][0]
    assert message == "visit-3.zip: holds files that trial.json does not name: extra.bin; remove them or name them"
    assert Trial.objects.count() == 0


@override_settings(ACLPRESS_MAX_REQUEST_BYTES=10_000)
def test_a_request_over_the_limit_is_refused_from_its_headers(clinic_world, trial_bundle, tmp_path) -> None:
    owner = clinic_world["client"](clinic_world["owner"])
    with mock.patch("sessions.bundles.accept_upload") as accept:
        response = _upload(owner, clinic_world["session_a"], zip_folder(trial_bundle, tmp_path / "b.zip"))
    assert response.status_code == 413 and "limit is" in response.json()["detail"]
    accept.assert_not_called()


@override_settings(ACLPRESS_MAX_UNZIPPED_BYTES=1_000_000)
def test_a_zip_that_unpacks_beyond_the_limit_is_refused(clinic_world, tmp_path) -> None:
    archive = tmp_path / "bomb.zip"
    with zipfile.ZipFile(archive, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("trial.json", "{}")
        zf.writestr("keypoints.csv", b"0" * 5_000_000)  # 5 MB of zeros compress to a few kB
    owner = clinic_world["client"](clinic_world["owner"])
    response = _upload(owner, clinic_world["session_a"], archive)
    assert response.status_code == 400 and "byte limit" in json.dumps(response.json())
    assert Trial.objects.count() == 0


def test_a_machines_pose_regions_are_validated(clinic_world) -> None:
    owner = clinic_world["client"](clinic_world["owner"])
    url = f"/api/v1/machines/{clinic_world['machine_a'].pk}/"
    bad = owner.patch(url, {"pose_regions": {"left": [10, 10, 5, 20]}}, format="json")
    assert bad.status_code == 400 and "x0 < x1" in json.dumps(bad.json())
    good = owner.patch(url, {"pose_regions": {"left": [0, 100, 900, 700]}}, format="json")
    assert good.status_code == 200 and good.json()["pose_regions"] == {"left": [0, 100, 900, 700]}


def test_a_retried_upload_with_the_same_idempotency_key_makes_one_trial(clinic_world, trial_bundle, tmp_path) -> None:
    owner = clinic_world["client"](clinic_world["owner"])
    archive = zip_folder(trial_bundle, tmp_path / "b.zip")
    answers = []
    with mock.patch("sessions.tasks.process_trial.apply_async"):
        for _ in range(2):
            with open(archive, "rb") as handle:
                answers.append(
                    owner.post(
                        "/api/v1/trials/",
                        {"session": clinic_world["session_a"].pk, "bundle": handle},
                        format="multipart",
                        HTTP_IDEMPOTENCY_KEY="upload-7f3a",
                    )
                )
    assert [a.status_code for a in answers] == [201, 201]
    assert answers[0].json()["id"] == answers[1].json()["id"] and Trial.objects.count() == 1
    assert answers[1].headers["Idempotent-Replayed"] == "true"
    # Keys are per user: another member's same key is a new upload.
    colleague = clinic_world["client"](clinic_world["colleague"])
    with open(archive, "rb") as handle, mock.patch("sessions.tasks.process_trial.apply_async"):
        other = colleague.post(
            "/api/v1/trials/",
            {"session": clinic_world["session_a"].pk, "bundle": handle},
            format="multipart",
            HTTP_IDEMPOTENCY_KEY="upload-7f3a",
        )
    assert other.status_code == 201 and other.json()["id"] != answers[0].json()["id"]


def test_an_upload_that_names_no_machine_gets_the_clinics_default(clinic_world, trial_bundle, tmp_path) -> None:
    """Regression: the page used the first machine, the API none, import_cohort a hard-coded name."""
    owner = clinic_world["client"](clinic_world["owner"])
    with mock.patch("sessions.tasks.process_trial.apply_async"):
        response = _upload(owner, clinic_world["session_a"], zip_folder(trial_bundle, tmp_path / "b.zip"))
    assert response.json()["machine"] == clinic_world["machine_a"].pk == clinic_world["clinic_a"].default_machine_id
