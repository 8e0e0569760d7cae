"""Bounds, uniqueness and query parameters: each bad value is a 400 naming its field, never a 500."""

from __future__ import annotations

import datetime

import pytest

from patients.models import Machine
from sessions.models import Session


def _owner(world):
    return world["client"](world["owner"])


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("sled_mass_kg", 1e308),
        ("r1_m", 5.0),
        ("encoder_counts_per_rev", 1e12),
        ("friction_n", 1e9),
        ("name", "MD\x07122"),
    ],
)
def test_it_refuses_machine_values_outside_their_bounds(clinic_world, field: str, value) -> None:
    response = _owner(clinic_world).post("/api/v1/machines/", {"name": "M2", field: value}, format="json")
    assert response.status_code == 400 and field in response.json()["errors"]
    assert not Machine.objects.filter(name="M2").exists()


def test_it_stores_null_pose_regions_as_none(clinic_world) -> None:
    """Regression: a null ``pose_regions`` reached the NOT NULL column (IntegrityError, a 500)."""
    owner = _owner(clinic_world)
    response = owner.post("/api/v1/machines/", {"name": "M3", "pose_regions": None}, format="json")
    assert response.status_code == 201 and response.json()["pose_regions"] == {}
    machine = clinic_world["machine_a"]
    assert owner.patch(f"/api/v1/machines/{machine.pk}/", {"pose_regions": None}, format="json").status_code == 200


@pytest.mark.parametrize(
    ("field", "value"),
    [("birth_year", datetime.date.today().year + 1), ("surgery_date", "2999-01-01"), ("mass_kg", 1e308)],
)
def test_it_refuses_patient_values_out_of_sense(clinic_world, field: str, value) -> None:
    response = _owner(clinic_world).patch(f"/api/v1/patients/{clinic_world['patient_a'].pk}/", {field: value})
    assert response.status_code == 400 and field in response.json()["errors"]


@pytest.mark.parametrize(("field", "value"), [("week", 53), ("week", 2147483648), ("body_mass_kg", -1)])
def test_it_refuses_session_values_out_of_range(clinic_world, field: str, value) -> None:
    response = _owner(clinic_world).patch(f"/api/v1/sessions/{clinic_world['session_a'].pk}/", {field: value})
    assert response.status_code == 400 and field in response.json()["errors"]


def test_it_keeps_one_session_per_patient_and_week(clinic_world, client) -> None:
    """Regression: two week-1 sessions made the patient page raise MultipleObjectsReturned."""
    patient = clinic_world["patient_a"]
    response = _owner(clinic_world).post(
        "/api/v1/sessions/", {"patient": patient.pk, "week": 1, "date": "2026-01-12"}, format="json"
    )
    assert response.status_code == 400 and "week" in response.json()["errors"]
    client.force_login(clinic_world["owner"])
    page = client.post(f"/patients/{patient.pk}/sessions/new/", {"week": 1, "date": "2026-01-12"})
    assert page.status_code == 200 and "already has a session in week 1" in page.content.decode()
    assert Session.objects.filter(patient=patient, week=1).count() == 1


def test_it_refuses_a_week_past_the_programme_on_the_upload_page(clinic_world, client) -> None:
    """Regression: week 2147483648 overflowed the integer column (a 500)."""
    client.force_login(clinic_world["owner"])
    page = client.post(
        "/upload/advanced/", {"patient": clinic_world["patient_a"].pk, "week": 2147483648, "date": "2026-01-12"}
    )
    assert page.status_code == 200 and "52" in page.content.decode()


@pytest.mark.parametrize(
    "query",
    [
        "/api/v1/trials/?modified_since=2026-01-01T00:00:00%2B16:00",
        "/api/v1/trials/?page=abc",
        "/api/v1/trials/?page=",
        "/api/v1/trials/?page=0",
        "/api/v1/patients/?group=neither",
        "/api/v1/patients/?clinic=1.0",
        "/api/v1/trials/?status=",
        "/api/v1/cohort/summary/?format=",
        "/api/v1/patients/1/progress/?load=nan",
        "/api/v1/patients/1/progress/?load=inf",
        "/api/v1/patients/1/progress/?load=-0.5",
    ],
)
def test_it_answers_400_to_bad_query_parameters(clinic_world, query: str) -> None:
    query = query.replace("/patients/1/", f"/patients/{clinic_world['patient_a'].pk}/")
    assert _owner(clinic_world).get(query).status_code == 400


def test_it_answers_another_clinics_id_in_a_filter_as_a_missing_one(clinic_world) -> None:
    """Regression: ``?session=<another clinic's>`` gave 200 and ``?session=<missing>`` 400: an existence oracle."""
    owner = _owner(clinic_world)
    for path, theirs in (
        ("/api/v1/trials/?session=", clinic_world["session_b"].pk),
        ("/api/v1/sessions/?patient=", clinic_world["patient_b"].pk),
        ("/api/v1/audit/?patient=", clinic_world["patient_b"].pk),
        ("/api/v1/patients/?clinic=", clinic_world["clinic_b"].pk),
    ):
        their_answer, missing = owner.get(f"{path}{theirs}"), owner.get(f"{path}999999")
        assert their_answer.status_code == missing.status_code == 200
        assert their_answer.json() == missing.json() and missing.json()["count"] == 0
    assert owner.get(f"/api/v1/sessions/?patient={clinic_world['patient_a'].pk}").json()["count"] == 1


def test_it_survives_a_nul_in_the_patient_search(clinic_world, client) -> None:
    client.force_login(clinic_world["owner"])
    assert client.get("/?q=%00P01").status_code == 200


def test_the_schema_documents_the_error_answers(clinic_world) -> None:
    schema = _owner(clinic_world).get("/api/schema/?format=json").json()
    trial = schema["paths"]["/api/v1/trials/{id}/"]["get"]["responses"]
    assert {"200", "400", "401", "404"} <= set(trial)
    assert "409" in schema["paths"]["/api/v1/trials/{id}/results/"]["get"]["responses"]
    page = next(p for p in schema["paths"]["/api/v1/trials/"]["get"]["parameters"] if p["name"] == "page")
    assert page["schema"]["minimum"] == 1
