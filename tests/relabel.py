"""Copies of a trial bundle whose keypoints a detector relabelled, and a track's error against the truth."""

from __future__ import annotations

import csv
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np

from estimation.kinematics import Kinematics
from estimation.tools.truth import Truth


def relabelled_copy(bundle: Path, out: Path, label: Callable[[float, str], str]) -> Path:
    """A copy of ``bundle`` whose keypoints.csv rows carry ``label(time_s, joint)`` as their joint."""
    shutil.copytree(bundle, out)
    path = out / "keypoints.csv"
    with path.open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    for row in rows:
        row["joint"] = label(float(row["time_s"]), row["joint"])
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return out


def other_side(joint: str) -> str:
    """``hip_left`` for ``hip_right`` and so on; a joint without a side as it is."""
    part, _, side = joint.rpartition("_")
    return {"left": f"{part}_right", "right": f"{part}_left"}.get(side, joint)


def track_error(kinematics: Kinematics, truth: Truth, relative: str) -> float:
    """RMS of a camera-only track against the true sled, as a share of the true travel."""
    series = truth.series(relative)
    true = np.interp(kinematics.track.time_s, series[:, 0], series[:, 1])
    return float(np.sqrt(np.mean((kinematics.track.smoothed_m - true) ** 2)) / np.ptp(true))
