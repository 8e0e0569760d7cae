"""Roles on every write route: the owner (clinic admin), a colleague (therapist), an outsider (404)."""

from __future__ import annotations

from unittest import mock

import pytest
from django.core.files.base import ContentFile

from patients.models import AuditEvent, Membership, Patient
from sessions.models import Session, Trial, TrialFile


def _routes(world) -> dict[str, tuple[str, str, dict]]:
    """Each write route: method, path, body."""
    trial = Trial.objects.create(session=world["session_a"], leg="left", load_fraction_bw=0.5)
    machine = world["machine_a"].pk
    return {
        "create machine": ("post", "/api/v1/machines/", {"name": "MD-200"}),
        "change machine": ("patch", f"/api/v1/machines/{machine}/", {"friction_n": 5.0}),
        "change clinic": ("patch", f"/api/v1/clinics/{world['clinic_a'].pk}/", {"symmetry_threshold_pct": 85}),
        "delete patient": ("delete", f"/api/v1/patients/{world['patient_a'].pk}/", {}),
        "delete session": ("delete", f"/api/v1/sessions/{world['session_a'].pk}/", {}),
        "delete trial": ("delete", f"/api/v1/trials/{trial.pk}/", {}),
        "create patient": ("post", "/api/v1/patients/", {"code": "P77", "group": "control"}),
        "change patient": ("patch", f"/api/v1/patients/{world['patient_a'].pk}/", {"mass_kg": 80}),
        "create session": (
            "post",
            "/api/v1/sessions/",
            {"patient": world["patient_a"].pk, "week": 2, "date": "2026-01-12"},
        ),
        "process trial": ("post", f"/api/v1/trials/{trial.pk}/process/", {}),
    }


#: What each persona gets: admins everything; therapists record and view; outsiders nothing exists.
EXPECTED = {
    "create machine": (201, 403, 403),
    "change machine": (200, 403, 404),
    "change clinic": (200, 403, 404),
    "delete patient": (204, 403, 404),
    "delete session": (204, 403, 404),
    "delete trial": (204, 403, 404),
    "create patient": (201, 201, 201),
    "change patient": (200, 200, 404),
    "create session": (201, 201, 400),
    "process trial": (202, 202, 404),
}


@pytest.mark.parametrize("route", sorted(EXPECTED))
@pytest.mark.parametrize("persona", ["owner", "colleague", "outsider"])
def test_each_role_gets_its_answer_on_each_write_route(clinic_world, route: str, persona: str) -> None:
    method, path, body = _routes(clinic_world)[route]
    client = clinic_world["client"](clinic_world[persona])
    with mock.patch("sessions.tasks.process_trial.apply_async"):
        response = getattr(client, method)(path, body, format="json")
    expected = EXPECTED[route][("owner", "colleague", "outsider").index(persona)]
    assert response.status_code == expected, response.content


def test_deleting_a_patient_archives_it_recoverably_and_audits_it(clinic_world) -> None:
    owner = clinic_world["client"](clinic_world["owner"])
    patient = clinic_world["patient_a"]
    assert owner.delete(f"/api/v1/patients/{patient.pk}/").status_code == 204
    assert owner.get(f"/api/v1/patients/{patient.pk}/").status_code == 404
    assert owner.get(f"/api/v1/sessions/{clinic_world['session_a'].pk}/").status_code == 404
    assert Session.objects.filter(patient=patient).exists()  # nothing cascaded away
    assert AuditEvent.objects.filter(patient=patient, action="delete").exists()
    assert owner.post(f"/api/v1/patients/{patient.pk}/restore/").status_code == 200
    assert owner.get(f"/api/v1/sessions/{clinic_world['session_a'].pk}/").status_code == 200
    assert Patient.objects.get(pk=patient.pk).archived_at is None


def test_a_therapist_cannot_change_a_machine_on_its_page(clinic_world, client) -> None:
    client.force_login(clinic_world["colleague"])
    response = client.post(f"/machines/{clinic_world['machine_a'].pk}/", {"name": "renamed"})
    assert response.status_code == 403


def test_deleting_a_trial_removes_its_stored_files(clinic_world, django_capture_on_commit_callbacks) -> None:
    """Regression: deleting trials or overlays left their files in storage."""
    trial = Trial.objects.create(session=clinic_world["session_a"], leg="left")
    record = TrialFile(trial=trial, kind="keypoints", name="keypoints.csv", original_name="k.csv", size=1, sha256="x")
    record.file.save("keypoints.csv", ContentFile(b"t"), save=True)
    storage, name = record.file.storage, record.file.name
    assert storage.exists(name)
    with django_capture_on_commit_callbacks(execute=True):
        assert clinic_world["client"](clinic_world["owner"]).delete(f"/api/v1/trials/{trial.pk}/").status_code == 204
    assert not storage.exists(name)


def test_a_clinic_admin_manages_the_clinics_members(clinic_world) -> None:
    owner = clinic_world["client"](clinic_world["owner"])
    clinic = clinic_world["clinic_a"].pk
    weak = owner.post("/api/v1/members/", {"clinic": clinic, "username": "newbie", "password": "12345678"})
    assert weak.status_code == 400 and "password" in weak.json()["errors"]
    added = owner.post(
        "/api/v1/members/",
        {"clinic": clinic, "username": "newbie", "password": "a-long-new-pass-9", "role": "therapist"},
    )
    assert added.status_code == 201, added.content
    member = added.json()["id"]
    assert "password" not in added.json()
    assert owner.patch(f"/api/v1/members/{member}/", {"role": "admin"}).json()["role"] == "admin"
    assert owner.delete(f"/api/v1/members/{member}/").status_code == 204
    mine = Membership.objects.get(user=clinic_world["owner"]).pk
    assert owner.delete(f"/api/v1/members/{mine}/").status_code == 403  # a clinic keeps its admin
    assert owner.post("/api/v1/members/", {"clinic": clinic_world["clinic_b"].pk, "username": "x"}).status_code == 400


def test_therapists_and_outsiders_cannot_manage_members(clinic_world) -> None:
    colleague = clinic_world["client"](clinic_world["colleague"])
    body = {"clinic": clinic_world["clinic_a"].pk, "username": "sneaky", "password": "a-long-new-pass-9"}
    assert colleague.post("/api/v1/members/", body).status_code == 403
    assert colleague.get("/api/v1/members/").json()["count"] == 0
    theirs = Membership.objects.get(user=clinic_world["colleague"]).pk
    outsider = clinic_world["client"](clinic_world["outsider"])
    assert outsider.get(f"/api/v1/members/{theirs}/").status_code == 404
