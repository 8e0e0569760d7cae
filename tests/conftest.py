"""Shared fixtures: an analytic stereo rig and one seeded synthetic cohort per test session."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from estimation.calibration import Camera
from estimation.synth import CohortSpec, generate_cohort


def make_rig(*, yaw_deg: float = 0.0, baseline_m: float = 0.12, distortion: bool = True) -> list[Camera]:
    """A ZED-like pair (left camera = world frame), optionally yawed right camera."""
    k = np.array([[700.0, 0.0, 640.0], [0.0, 700.0, 360.0], [0.0, 0.0, 1.0]])
    dist = np.array([-0.17, 0.028, 0.0004, -0.0002, 0.0]) if distortion else np.zeros(5)
    yaw = math.radians(yaw_deg)
    rot = np.array([[math.cos(yaw), 0, math.sin(yaw)], [0, 1, 0], [-math.sin(yaw), 0, math.cos(yaw)]])
    centre = np.array([baseline_m, 0.0, 0.0])
    return [
        Camera("left", k, dist, np.eye(3), np.zeros(3), (1280, 720)),
        Camera("right", k.copy(), dist, rot, -rot @ centre, (1280, 720)),
    ]


@pytest.fixture(scope="session")
def small_cohort(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The `--small` synthetic cohort (seed 11), written once per session."""
    folder = tmp_path_factory.mktemp("cohort")
    generate_cohort(folder, seed=11, spec=CohortSpec.small())
    return folder
