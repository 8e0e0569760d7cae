"""Real Celery workers for the integration tests, on the test database, each in its own process group."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from django.conf import settings
from django.db import connection

ROOT = Path(__file__).resolve().parent.parent


def worker_env(broker: str, **extra: str) -> dict[str, str]:
    """The environment of a process that works on this test run's database through ``broker``."""
    db = settings.DATABASES["default"]
    url = f"postgres://{db['USER']}@{db['HOST']}:{db['PORT']}/{connection.settings_dict['NAME']}"
    return dict(os.environ, DATABASE_URL=url, CELERY_BROKER_URL=broker, **extra)


class Worker:
    """``celery worker`` (with an embedded beat when ``beat``), started and killed as the test says."""

    def __init__(self, broker: str, folder: Path, *, concurrency: int = 1, beat: bool = False, **env: str) -> None:
        self.broker, self.folder, self.concurrency, self.beat, self.env = broker, folder, concurrency, beat, env
        self.process: subprocess.Popen | None = None
        self.starts = 0
        #: Every process group started: a main process killed with -9 leaves its pool behind in its group.
        self.groups: list[int] = []

    def start(self) -> subprocess.Popen:
        self.starts += 1
        log = self.folder / f"worker-{self.starts}.log"
        beat = ["-B", "--schedule", str(self.folder / f"beat-{self.starts}")] if self.beat else []
        self.process = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "celery",
                "-A",
                "aclpress_web",
                "worker",
                *beat,
                "--pool",
                "prefork",
                "--concurrency",
                str(self.concurrency),
                "-l",
                "info",
                "--without-gossip",
                "--without-mingle",
                "--without-heartbeat",
            ],
            cwd=ROOT,
            env=worker_env(self.broker, **self.env),
            stdout=open(log, "wb"),
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        self.groups.append(self.process.pid)
        deadline = time.monotonic() + 60
        while b"ready." not in log.read_bytes():
            if self.process.poll() is not None or time.monotonic() > deadline:
                raise AssertionError(f"the worker did not start:\n{log.read_text()}")
            time.sleep(0.1)
        return self.process

    def children(self) -> list[int]:
        found = subprocess.run(["pgrep", "-P", str(self.process.pid)], capture_output=True, text=True).stdout
        return [int(pid) for pid in found.split()]

    def kill_group(self) -> None:
        os.killpg(self.process.pid, signal.SIGKILL)
        self.process.wait()

    def kill_every_group(self) -> None:
        """SIGKILL every process group this worker ever started, so that no orphaned pool outlives the test."""
        for group in self.groups:
            try:
                os.killpg(group, signal.SIGKILL)
            except ProcessLookupError:
                pass
        if self.process is not None:
            self.process.wait()

    def stop(self) -> None:
        """SIGTERM (a warm shutdown), then the whole group if it lingers."""
        if self.process is None or self.process.poll() is not None:
            return
        self.process.send_signal(signal.SIGTERM)
        try:
            self.process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.kill_group()
