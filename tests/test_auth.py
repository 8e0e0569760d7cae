"""Logins and tokens: lock-out after repeated failures, tokens that expire and can be revoked."""

from __future__ import annotations

from datetime import timedelta

from django.test import override_settings
from django.utils import timezone
from rest_framework.authtoken.models import Token
from rest_framework.test import APIClient


def _token(client: APIClient, password: str):
    return client.post("/api/v1/auth/token/", {"username": "owner", "password": password})


@override_settings(AXES_FAILURE_LIMIT=5)
def test_it_locks_the_token_endpoint_after_five_wrong_passwords(clinic_world) -> None:
    """Regression: 300 wrong passwords, and the right one still worked."""
    client = APIClient()
    assert [_token(client, "wrong").status_code for _ in range(4)] == [400] * 4
    assert _token(client, "wrong").status_code in (400, 429)  # the fifth failure locks
    assert _token(client, "owner-pass-1").status_code == 429  # the right password, locked out too
    other = APIClient(REMOTE_ADDR="10.0.0.9")  # the same user from another address is not locked
    assert _token(other, "owner-pass-1").status_code == 200


@override_settings(AXES_FAILURE_LIMIT=3)
def test_it_locks_the_login_page_after_repeated_failures(clinic_world, client) -> None:
    for _ in range(3):
        client.post("/accounts/login/", {"username": "owner", "password": "wrong"})
    locked = client.post("/accounts/login/", {"username": "owner", "password": "owner-pass-1"})
    assert locked.status_code == 429


@override_settings(ACLPRESS_TOKEN_TTL_H=24)
def test_an_expired_token_is_refused_and_a_new_one_issued(clinic_world) -> None:
    client = APIClient()
    first = _token(client, "owner-pass-1").json()["token"]
    Token.objects.filter(key=first).update(created=timezone.now() - timedelta(hours=25))
    client.credentials(HTTP_AUTHORIZATION=f"Token {first}")
    refused = client.get("/api/v1/patients/")
    assert refused.status_code == 401 and "expired" in refused.json()["detail"]
    second = _token(APIClient(), "owner-pass-1").json()
    assert second["token"] != first and second["expires"]


def test_a_revoked_token_no_longer_works(clinic_world) -> None:
    client = APIClient()
    key = _token(client, "owner-pass-1").json()["token"]
    client.credentials(HTTP_AUTHORIZATION=f"Token {key}")
    assert client.delete("/api/v1/auth/token/").status_code == 204
    assert client.get("/api/v1/patients/").status_code == 401
