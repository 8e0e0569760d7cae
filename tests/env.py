"""Loaded with ``-p tests.env`` before pytest-django imports the settings (which read these)."""

import os
import tempfile
from pathlib import Path

os.environ.setdefault("SECRET_KEY", "tests-only-not-secret")
os.environ.setdefault("ACLPRESS_VAR_DIR", str(Path(__file__).resolve().parent.parent / "var" / "test"))
# Uploads of one test run never meet another run's files.
os.environ.setdefault("MEDIA_ROOT", tempfile.mkdtemp(prefix="aclpress-test-media-"))
# The test servers speak plain HTTP; production's HTTPS settings are checked in test_settings.
os.environ.setdefault("ACLPRESS_HTTPS", "0")
# A test that changes data and reads a page again expects the page to show the change at once.
os.environ.setdefault("ACLPRESS_INPUTS_KEY_TTL_S", "0")
