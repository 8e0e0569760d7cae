"""Scratch folders for uploads and runs, removed on every path, including a killed process.

Each folder's name carries the process id that made it. A normal exit removes the folder
(``TemporaryDirectory``); a process killed with SIGKILL cannot, so :func:`clean_scratch` removes
folders whose process no longer exists. Workers call it at start-up and the sweeper calls it
every round. The scratch root is local to one machine, so a process id names a process there.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
import time
from pathlib import Path

from django.conf import settings

_OWNER = re.compile(r"^aclpress-[a-z]+-(\d+)-")
#: Requests time out long before this (gunicorn: 120 s), so a spool this old has no request left.
UPLOAD_SPOOL_MAX_AGE_S = 3600


def scratch_dir(purpose: str) -> tempfile.TemporaryDirectory:
    """A temporary folder under ``ACLPRESS_SCRATCH_DIR``, named for ``purpose`` and this process."""
    root = Path(settings.ACLPRESS_SCRATCH_DIR)
    root.mkdir(parents=True, exist_ok=True)
    return tempfile.TemporaryDirectory(prefix=f"aclpress-{purpose}-{os.getpid()}-", dir=root)


def process_alive(pid: int) -> bool:
    """Whether a process of this machine with this id exists (the scratch folders' and the claims' test)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # someone else's process: alive
    return True


def clean_scratch() -> int:
    """Remove scratch folders whose process has died, and orphaned upload spools; returns how many."""
    root = Path(settings.ACLPRESS_SCRATCH_DIR)
    removed = 0
    for entry in root.glob("aclpress-*") if root.is_dir() else ():
        owner = _OWNER.match(entry.name)
        if owner and not process_alive(int(owner.group(1))):
            shutil.rmtree(entry, ignore_errors=True)
            removed += 1
    # Django's spooled uploads carry no process id; none is older than an hour while its request lives.
    spool, cutoff = Path(settings.FILE_UPLOAD_TEMP_DIR), time.time() - UPLOAD_SPOOL_MAX_AGE_S
    for entry in spool.glob("*.upload*") if spool.is_dir() else ():
        if entry.stat().st_mtime < cutoff:
            entry.unlink(missing_ok=True)
            removed += 1
    return removed
