"""Schemathesis over the live OpenAPI schema: no request, valid or not, gets a 5xx or breaks the schema.

It runs in the integration pass (PostgreSQL: its errors, such as a time-zone offset out of range,
are the ones a client meets) on the in-process WSGI app, as a clinic admin with a token, so every
route is reached past authentication. ``ACLPRESS_FUZZ_EXAMPLES`` bounds the cases per operation.

Every check runs except "positive data acceptance": a schema cannot say "a session of your
clinic" or "a zip holding a valid trial bundle", so a body that is valid by the schema but names
a missing session or carries random bytes as a bundle is rightly a 400.
"""

from __future__ import annotations

import datetime
import os

import pytest
import schemathesis
from django.contrib.auth import get_user_model
from django.core.wsgi import get_wsgi_application
from hypothesis import HealthCheck, settings
from rest_framework.authtoken.models import Token
from rest_framework.test import APIClient
from schemathesis.specs.openapi.checks import positive_data_acceptance

from patients.models import Clinic, Machine, Membership, Patient
from sessions.models import Session

pytestmark = [pytest.mark.integration, pytest.mark.django_db(transaction=True)]
EXAMPLES = int(os.environ.get("ACLPRESS_FUZZ_EXAMPLES", "25"))


# Loaded at collection (pytest-django has set Django up by then; the schema view needs no database).
# Not schemathesis.pytest.from_fixture: 4.32 reads a node attribute that pytest 9 no longer has.
schema = schemathesis.openapi.from_wsgi("/api/schema/?format=json", get_wsgi_application())


@pytest.fixture()
def admin() -> object:
    user = get_user_model().objects.create_user("fuzz-admin", password="fuzz-admin-pass-1")
    clinic = Clinic.objects.create(name="Fuzz clinic")
    Membership.objects.create(user=user, clinic=clinic, role=Membership.ADMIN)
    clinic.adopt_if_first(Machine.objects.create(clinic=clinic, name="MD-122"))
    patient = Patient.objects.create(clinic=clinic, code="F01", group="aclr", involved_leg="left")
    Session.objects.create(patient=patient, week=1, date=datetime.date(2026, 1, 5))
    return user


@schema.parametrize()
@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
def test_the_api_never_answers_5xx_and_matches_its_schema(case, admin) -> None:
    # A token per case: the fuzzer's own DELETE /auth/token/ revokes the one it is sent with.
    token, _ = Token.objects.get_or_create(user=admin)
    # identity: the WSGI transport hands back the body as the server sent it, without undoing a gzip
    # Content-Encoding as an HTTP client does (tests/test_pages.py checks the compression itself).
    headers = {"Authorization": f"Token {token.key}", "Accept-Encoding": "identity"}
    case.call_and_validate(headers=headers, excluded_checks=[positive_data_acceptance])


def _operations_with_a_body(client) -> list[tuple[str, str, list[str]]]:
    """(method, path template, media types) of every operation whose request has a body."""
    document = client.get("/api/schema/?format=json").json()
    found = []
    for path, item in document["paths"].items():
        for method, operation in item.items():
            body = operation.get("requestBody", {}).get("content", {}) if isinstance(operation, dict) else {}
            if body:
                found.append((method, path, sorted(body)))
    return found


def _hostile_bodies() -> dict[str, tuple[bytes, str]]:
    deep = 3000  # past Python's recursion limit: the json module raises RecursionError
    return {
        "nested 3,000 deep": (('{"a":' * deep + "1" + "}" * deep).encode(), "application/json"),
        "over the JSON limit": (b'{"notes": "' + b"x" * (11 * 1024 * 1024) + b'"}', "application/json"),
        "a multipart body nested deep in a field": (
            b'--B\r\nContent-Disposition: form-data; name="session"\r\n\r\n' + b"[" * deep + b"\r\n--B--\r\n",
            "multipart/form-data; boundary=B",
        ),
    }


def test_every_operation_answers_hostile_bodies_with_a_json_4xx(admin) -> None:
    """Each operation with a request body, sent a deeply nested body, an oversized one and a bad multipart body."""
    client = APIClient()
    token, _ = Token.objects.get_or_create(user=admin)
    client.credentials(HTTP_AUTHORIZATION=f"Token {token.key}")
    ids = {"id": Session.objects.get().pk, "pk": Session.objects.get().pk}
    operations = _operations_with_a_body(client)
    assert len(operations) >= 8, operations  # the schema's writes were found (patients, sessions, trials, ...)
    answered = {}
    for method, template, _media in operations:
        path = template.format(**ids)
        for what, (body, content_type) in _hostile_bodies().items():
            response = getattr(client, method)(path, body, content_type=content_type)
            answered[(method, template, what)] = response.status_code
            # A multipart field's text is only a string to the API (a PATCH may ignore it: 200).
            lowest = 200 if content_type.startswith("multipart/") else 400
            assert lowest <= response.status_code < 500, (method, template, what, response.status_code)
            assert response["Content-Type"].startswith("application/json"), (method, template, what)
    assert any(code == 413 for code in answered.values())
