"""The API's conventions: trials carry their patient, lists order, search and page within bounds,
unknown parameters are refused by name, every error has one shape, and the docs need no internet."""

from __future__ import annotations

import datetime
import re

import pytest
from django.test import Client

from sessions.models import Session, Trial


@pytest.fixture()
def trials(clinic_world):
    """Two trials of P01 (clinic A) and one of a second patient there, and one of clinic B's patient."""
    made = {}
    for key, session in (("a1", "session_a"), ("a2", "session_a"), ("b", "session_b")):
        made[key] = Trial.objects.create(session=clinic_world[session], leg="left", load_fraction_bw=0.5)
    other = clinic_world["patient_a"].__class__.objects.create(
        clinic=clinic_world["clinic_a"], code="P02", group="control", involved_leg="right"
    )
    other_session = Session.objects.create(patient=other, date=datetime.date(2026, 1, 12), week=1)
    made["p02"] = Trial.objects.create(session=other_session, leg="right", load_fraction_bw=0.3)
    made["p02_patient"] = other
    return made


def test_it_gives_each_trial_its_patient_and_filters_by_it(clinic_world, trials) -> None:
    """Regression: ``?patient=1`` was silently ignored and listed every patient's trials."""
    owner = clinic_world["client"](clinic_world["owner"])
    p01 = clinic_world["patient_a"].pk
    listed = owner.get(f"/api/v1/trials/?patient={p01}").json()["results"]
    assert {t["id"] for t in listed} == {trials["a1"].pk, trials["a2"].pk}
    assert {t["patient"] for t in listed} == {p01}
    # Another clinic's patient matches nothing, as a missing one does: a filter discloses nothing.
    assert owner.get(f"/api/v1/trials/?patient={clinic_world['patient_b'].pk}").json()["results"] == []
    assert owner.get(f"/api/v1/trials/{trials['p02'].pk}/").json()["patient"] == trials["p02_patient"].pk


@pytest.mark.parametrize(
    "path",
    ["/api/v1/trials/?patiet=1", "/api/v1/patients/?ordering=code&colour=red", "/api/v1/cohort/summary/?clinc=1"],
)
def test_an_unknown_query_parameter_is_a_400_naming_it(clinic_world, trials, path) -> None:
    response = clinic_world["client"](clinic_world["owner"]).get(path)
    assert response.status_code == 400
    body = response.json()
    unknown = re.search(r"[?&](patiet|colour|clinc)=", path).group(1)
    assert list(body["errors"]) == [unknown]
    assert body["detail"].startswith(f"{unknown}: is not a query parameter")


def test_a_detail_view_takes_no_list_filters(clinic_world, trials) -> None:
    owner = clinic_world["client"](clinic_world["owner"])
    assert owner.get(f"/api/v1/trials/{trials['a1'].pk}/?status=done").status_code == 400
    assert owner.get(f"/api/v1/trials/{trials['a1'].pk}/?format=json").status_code == 200


def test_lists_order_by_their_documented_fields(clinic_world, trials) -> None:
    owner = clinic_world["client"](clinic_world["owner"])
    ids = [t["id"] for t in owner.get("/api/v1/trials/?ordering=-id").json()["results"]]
    assert ids == sorted(ids, reverse=True) and len(ids) == 3
    codes = [p["code"] for p in owner.get("/api/v1/patients/?ordering=-code").json()["results"]]
    assert codes == ["P02", "P01"]
    wrong = owner.get("/api/v1/trials/?ordering=error")
    assert wrong.status_code == 400
    assert "choose from" in wrong.json()["errors"]["ordering"][0]


def test_it_searches_patients_by_code(clinic_world, trials) -> None:
    owner = clinic_world["client"](clinic_world["owner"])
    assert [p["code"] for p in owner.get("/api/v1/patients/?search=p02").json()["results"]] == ["P02"]
    assert owner.get("/api/v1/patients/?search=B01").json()["results"] == []  # clinic B's code


@pytest.mark.parametrize(("size", "status"), [("2", 200), ("200", 200), ("201", 400), ("0", 400), ("x", 400)])
def test_page_size_is_bounded(clinic_world, trials, size, status) -> None:
    response = clinic_world["client"](clinic_world["owner"]).get(f"/api/v1/trials/?page_size={size}")
    assert response.status_code == status
    if status == 200:
        assert len(response.json()["results"]) == min(int(size), 3)


def test_every_error_has_one_shape(clinic_world, trials) -> None:
    """Regression: error bodies came as a string, a list or ``{"detail": ...}``; now a detail, and errors by field."""
    owner = clinic_world["client"](clinic_world["owner"])
    answers = {
        400: owner.post("/api/v1/sessions/", {"patient": clinic_world["patient_a"].pk, "week": 0}, format="json"),
        401: clinic_world["client"]().get("/api/v1/patients/"),
        404: owner.get(f"/api/v1/trials/{trials['b'].pk}/"),
        409: owner.get(f"/api/v1/trials/{trials['a1'].pk}/results/"),
        415: owner.post("/api/v1/patients/", "code=P03", content_type="text/plain"),
    }
    for status, response in answers.items():
        assert response.status_code == status, (status, response.content)
        body = response.json()
        assert isinstance(body["detail"], str) and body["detail"], (status, body)
    invalid = answers[400].json()
    assert set(invalid["errors"]) >= {"week", "date"}
    assert invalid["detail"].split(":")[0] in invalid["errors"]


def test_the_api_docs_need_no_internet(clinic_world, client: Client) -> None:
    """Regression: /api/docs/ loaded Swagger UI from a CDN at @latest, a blank page on an air-gapped network."""
    client.force_login(clinic_world["owner"])
    for path in ("/api/docs/", "/api/redoc/"):
        page = client.get(path).content.decode()
        assets = re.findall(r'(?:src|href)="([^"]+\.(?:js|css))"', page)
        assert assets, page[:500]
        assert all(a.startswith("/static/") for a in assets), assets
        assert "cdn" not in page.lower()
