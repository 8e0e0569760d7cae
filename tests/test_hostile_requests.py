"""Hostile and careless requests: each answers a clear 4xx in JSON, and nothing already stored changes.

Each test pins one defect found by probing a running server (deep nesting, oversized bodies, a
lock-out anyone could hold, unchecked files and filters, a reused idempotency key).
"""

from __future__ import annotations

import json
import shutil
import zipfile
from datetime import timedelta
from pathlib import Path
from unittest import mock

import pytest
from axes.models import AccessAttempt
from django.test import override_settings
from rest_framework.test import APIClient

from aclpress_web.celery import app as celery_app
from sessions.models import Trial
from tests.conftest import zip_folder

#: Deeper than Python's default recursion limit (1,000): the json module raises RecursionError.
DEEP = 3000


def _deep_json(depth: int = DEEP) -> str:
    return '{"a":' * depth + "1" + "}" * depth


def _upload(client, session, bundle_zip: Path, **headers):
    with open(bundle_zip, "rb") as handle:
        return client.post(
            "/api/v1/trials/", {"session": session.pk, "bundle": handle}, format="multipart", headers=headers
        )


@pytest.fixture()
def queued_only():
    """Uploads stay queued: the message is not sent (these tests are about the request)."""
    celery_app.conf.task_always_eager = False
    with mock.patch("sessions.tasks.process_trial.apply_async"):
        yield


@pytest.mark.parametrize("path", ["/api/v1/auth/token/", "/api/v1/patients/", "/api/v1/sessions/"])
def test_it_answers_deep_json_nesting_with_a_json_400(clinic_world, path) -> None:
    """Regression: a body nested 3,000 deep answered 500 (RecursionError), the token endpoint before login."""
    client = clinic_world["client"](clinic_world["owner"]) if "auth" not in path else APIClient()
    response = client.post(path, _deep_json(), content_type="application/json")
    assert response.status_code == 400
    assert response["Content-Type"].startswith("application/json")
    assert "nest" in response.json()["detail"]


def test_it_answers_a_deeply_nested_trial_json_with_a_400_naming_it(clinic_world, trial_bundle, tmp_path) -> None:
    bad = shutil.copytree(trial_bundle, tmp_path / "deep")
    (bad / "trial.json").write_text(_deep_json())
    response = _upload(
        clinic_world["client"](clinic_world["owner"]), clinic_world["session_a"], zip_folder(bad, tmp_path / "d.zip")
    )
    assert response.status_code == 400
    assert "trial.json" in response.json()["errors"] and "nest" in response.json()["detail"]
    assert Trial.objects.count() == 0


@override_settings(DATA_UPLOAD_MAX_MEMORY_SIZE=1000)
def test_it_answers_an_oversized_json_body_with_a_json_413(clinic_world) -> None:
    """Regression: a JSON body over DATA_UPLOAD_MAX_MEMORY_SIZE got Django's HTML 400."""
    owner = clinic_world["client"](clinic_world["owner"])
    body = json.dumps({"code": "P09", "group": "aclr", "notes": "x" * 2000})
    response = owner.post("/api/v1/patients/", body, content_type="application/json")
    assert response.status_code == 413
    assert response["Content-Type"].startswith("application/json")
    assert "limit" in response.json()["detail"]


def _token(client: APIClient, password: str) -> int:
    return client.post("/api/v1/auth/token/", {"username": "owner", "password": password}).status_code


@override_settings(AXES_FAILURE_LIMIT=3, AXES_COOLOFF_TIME=timedelta(minutes=15))
def test_attempts_during_a_lock_do_not_extend_it(clinic_world) -> None:
    """Regression: every attempt during the lock counted as a failure and restarted its window."""
    client = APIClient()
    for _ in range(3):
        _token(client, "wrong")
    locked = AccessAttempt.objects.get()
    assert [_token(client, "wrong") for _ in range(3)] + [_token(client, "owner-pass-1")] == [429] * 4
    during = AccessAttempt.objects.get()
    assert (during.attempt_time, during.failures_since_start) == (locked.attempt_time, locked.failures_since_start)
    # The window, counted from the failure that set the lock, has passed: the right password works.
    AccessAttempt.objects.update(attempt_time=locked.attempt_time - timedelta(minutes=16))
    assert _token(client, "owner-pass-1") == 200


@override_settings(AXES_FAILURE_LIMIT=3, ACLPRESS_TRUSTED_PROXIES=1)
def test_the_lock_is_keyed_on_the_forwarded_client_address_behind_a_proxy(clinic_world) -> None:
    """Regression: behind the TLS proxy every client shared REMOTE_ADDR, so one typist locked out everyone."""
    attacker = APIClient(REMOTE_ADDR="10.0.0.2", HTTP_X_FORWARDED_FOR="198.51.100.7")
    for _ in range(3):
        _token(attacker, "wrong")
    assert _token(attacker, "owner-pass-1") == 429
    therapist = APIClient(REMOTE_ADDR="10.0.0.2", HTTP_X_FORWARDED_FOR="203.0.113.5")
    assert _token(therapist, "owner-pass-1") == 200


@override_settings(AXES_FAILURE_LIMIT=3, ACLPRESS_TRUSTED_PROXIES=1)
def test_a_client_cannot_forge_its_address_past_the_trusted_proxy(clinic_world) -> None:
    """The proxy appends the address it saw; what the client put before it is not believed."""
    for forged in ("192.0.2.1", "192.0.2.2", "192.0.2.3"):
        client = APIClient(REMOTE_ADDR="10.0.0.2", HTTP_X_FORWARDED_FOR=f"{forged}, 198.51.100.7")
        _token(client, "wrong")
    fresh_forgery = APIClient(REMOTE_ADDR="10.0.0.2", HTTP_X_FORWARDED_FOR="192.0.2.99, 198.51.100.7")
    assert _token(fresh_forgery, "owner-pass-1") == 429


def test_a_named_frames_csv_is_validated_even_when_the_keypoints_carry_their_times(
    clinic_world, trial_bundle, tmp_path
) -> None:
    """Regression: a frames.csv going backwards was accepted (201) because keypoints.csv had its own times."""
    bad = shutil.copytree(trial_bundle, tmp_path / "frames")
    doc = json.loads((bad / "trial.json").read_text())
    doc["frame_times"] = "frames.csv"
    (bad / "trial.json").write_text(json.dumps(doc))
    (bad / "frames.csv").write_text("frame,time_s\n0,0.0\n1,0.2\n2,0.1\n")
    response = _upload(
        clinic_world["client"](clinic_world["owner"]), clinic_world["session_a"], zip_folder(bad, tmp_path / "f.zip")
    )
    assert response.status_code == 400
    assert "frames.csv" in response.json()["errors"], response.json()
    assert Trial.objects.count() == 0


def test_a_traversal_error_names_the_clients_zip(clinic_world, tmp_path) -> None:
    """Regression: the error was keyed ``upload.zip``, the server's temporary name."""
    archive = tmp_path / "visit-3.zip"
    with zipfile.ZipFile(archive, "w") as zf:
        zf.writestr("trial.json", "{}")
        zf.writestr("../../etc/passwd", "x")
    response = _upload(clinic_world["client"](clinic_world["owner"]), clinic_world["session_a"], archive)
    assert response.status_code == 400
    assert list(response.json()["errors"]) == ["visit-3.zip"]


def test_the_members_list_validates_its_clinic_filter(clinic_world) -> None:
    """Regression: ``/members/?clinic=abc`` answered 200 where every other list answers 400."""
    owner = clinic_world["client"](clinic_world["owner"])
    assert owner.get("/api/v1/members/?clinic=abc").status_code == 400
    mine = owner.get(f"/api/v1/members/?clinic={clinic_world['clinic_a'].pk}").json()["results"]
    assert {m["username"] for m in mine} == {"owner", "colleague"}
    assert owner.get(f"/api/v1/members/?clinic={clinic_world['clinic_b'].pk}").json()["results"] == []


@pytest.mark.parametrize("query", ["modified_since=2026-01-01T00:00:00Z%00", "status=done%00", "leg=left%01"])
def test_a_filter_with_a_control_character_is_a_400(clinic_world, query) -> None:
    """Regression: ``modified_since=...Z%00`` was accepted."""
    response = clinic_world["client"](clinic_world["owner"]).get(f"/api/v1/trials/?{query}")
    assert response.status_code == 400


def test_a_reused_idempotency_key_with_another_body_is_a_422(clinic_world, trial_bundle, tmp_path, queued_only) -> None:
    """Regression: the second, different upload silently got the first one's trial back."""
    owner = clinic_world["client"](clinic_world["owner"])
    first = _upload(
        owner, clinic_world["session_a"], zip_folder(trial_bundle, tmp_path / "a.zip"), **{"Idempotency-Key": "k1"}
    )
    assert first.status_code == 201
    again = _upload(
        owner, clinic_world["session_a"], zip_folder(trial_bundle, tmp_path / "b.zip"), **{"Idempotency-Key": "k1"}
    )
    assert again.status_code == 201 and again["Idempotent-Replayed"] == "true"
    other = shutil.copytree(trial_bundle, tmp_path / "other")
    doc = json.loads((other / "trial.json").read_text())
    doc["leg"] = "right" if doc["leg"] == "left" else "left"
    (other / "trial.json").write_text(json.dumps(doc))
    changed = _upload(
        owner, clinic_world["session_a"], zip_folder(other, tmp_path / "c.zip"), **{"Idempotency-Key": "k1"}
    )
    assert changed.status_code == 422
    assert "Idempotency-Key" in changed.json()["errors"]
    assert Trial.objects.count() == 1
