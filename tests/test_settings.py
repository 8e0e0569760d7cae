"""Settings from the environment: a bad value stops start-up naming the variable."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from django.core.exceptions import ImproperlyConfigured
from django.core.management import call_command
from django.core.management.base import CommandError

from aclpress_web.env import env_bool, env_int

ROOT = Path(__file__).resolve().parent.parent


def test_env_helpers_name_the_variable(monkeypatch) -> None:
    monkeypatch.setenv("SOME_FLAG", "maybe")
    with pytest.raises(ImproperlyConfigured, match="SOME_FLAG must be one of"):
        env_bool("SOME_FLAG")
    monkeypatch.setenv("SOME_COUNT", "ten")
    with pytest.raises(ImproperlyConfigured, match="SOME_COUNT must be a whole number"):
        env_int("SOME_COUNT", 3)
    monkeypatch.setenv("SOME_COUNT", "0")
    with pytest.raises(ImproperlyConfigured, match="SOME_COUNT must be at least 1"):
        env_int("SOME_COUNT", 3, minimum=1)
    monkeypatch.setenv("SOME_FLAG", "Yes")
    assert env_bool("SOME_FLAG") is True


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"DEBUG": "0", "SECRET_KEY": ""}, "SECRET_KEY must be set when DEBUG is off"),
        ({"DEBUG": "perhaps"}, "DEBUG must be one of"),
        ({"CELERY_BROKER_URL": "carrier-pigeon://x"}, "CELERY_BROKER_URL must be"),
        ({"ACLPRESS_MAX_UPLOAD_MB": "lots"}, "ACLPRESS_MAX_UPLOAD_MB must be a whole number"),
        ({"DATABASE_URL": "nosuchdb://x"}, "DATABASE_URL"),
    ],
)
def test_start_up_fails_loudly_on_a_bad_setting(changes: dict[str, str], message: str, tmp_path) -> None:
    env = dict(os.environ, DJANGO_SETTINGS_MODULE="aclpress_web.settings", ACLPRESS_VAR_DIR=str(tmp_path))
    env.update(changes)
    done = subprocess.run(
        [sys.executable, "-c", "import django; django.setup()"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode != 0
    assert message in done.stderr


def test_the_embedded_broker_keeps_its_control_files_under_the_var_folder(tmp_path: Path) -> None:
    # Regression: kombu's filesystem transport wrote celery.exchange into ./control of the working
    # directory, and those runtime files were committed.
    code = (
        "import django; django.setup()\n"
        "from aclpress_web.celery import app\n"
        "app.send_task('sessions.tasks.process_trial', args=(0,))\n"
    )
    env = dict(os.environ, DEBUG="1", ACLPRESS_VAR_DIR=str(tmp_path / "var"), PYTHONPATH=str(ROOT))
    env.pop("CELERY_BROKER_URL", None)
    env["DJANGO_SETTINGS_MODULE"] = "aclpress_web.settings"
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert not (tmp_path / "control").exists()
    assert (tmp_path / "var" / "broker" / "control" / "celery.exchange").is_file()


@pytest.mark.parametrize("password", ["password", "12345678", "1234567890"])
def test_add_clinic_user_runs_the_password_validators(db, password: str) -> None:
    """Regression: the command checked only the length, and took ``password`` and ``12345678``."""
    with pytest.raises(CommandError, match="--password: "):
        call_command("add_clinic_user", "Some clinic", "therapist", password=password)


def test_production_settings_pass_the_deployment_check(tmp_path: Path) -> None:
    """DEBUG off, HTTPS on by default: secure cookies, HSTS, SSL redirect behind the proxy header."""
    env = dict(
        os.environ,
        DEBUG="0",
        SECRET_KEY="a-production-secret-" + "x" * 50,
        ALLOWED_HOSTS="aclpress.example.org",
        ACLPRESS_VAR_DIR=str(tmp_path),
        DJANGO_SETTINGS_MODULE="aclpress_web.settings",
    )
    env.pop("ACLPRESS_HTTPS")
    env.pop("DJANGO_ALLOW_ASYNC_UNSAFE", None)  # set for the browser tests' live server, never in deployment
    done = subprocess.run(
        [sys.executable, "manage.py", "check", "--deploy", "--fail-level", "WARNING"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert "no issues" in done.stdout


@pytest.mark.parametrize(
    "changes",
    [{"ACLPRESS_HEARTBEAT_S": "30", "ACLPRESS_STALE_RUN_S": "60"}],
)
def test_start_up_refuses_a_stale_limit_under_three_heartbeats(changes: dict[str, str], tmp_path) -> None:
    env = dict(os.environ, DJANGO_SETTINGS_MODULE="aclpress_web.settings", ACLPRESS_VAR_DIR=str(tmp_path), **changes)
    done = subprocess.run(
        [sys.executable, "-c", "import django; django.setup()"], cwd=ROOT, env=env, capture_output=True, text=True
    )
    assert done.returncode != 0 and "must be at least three heartbeats" in done.stderr
