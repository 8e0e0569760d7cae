"""The image motion a view's keypoints share, read off the still working foot."""

from __future__ import annotations

import csv
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from estimation import estimate_kinematics, load_bundle
from estimation.still_reference import still_joint_motion
from estimation.tools.truth import Truth
from synth import CohortSpec, generate_cohort

TIMES = np.arange(0.0, 35.0, 0.125)


def _sway(times: np.ndarray) -> np.ndarray:
    """A slow sway of the whole image, (n, 2) px: 6 px over 9 s across, 3 px over 13 s up and down."""
    return np.column_stack([6.0 * np.sin(2 * math.pi * times / 9.0), 3.0 * np.cos(2 * math.pi * times / 13.0)])


def _hips(times: np.ndarray) -> np.ndarray:
    """A hip that moves 80 px along a slanted image line, one repetition every 2.5 s."""
    travel = 40.0 * (1 - np.cos(2 * math.pi * times / 2.5))
    return np.column_stack([600.0 + 0.9 * travel, 450.0 - 0.4 * travel])


def test_it_reads_the_shared_sway_off_a_still_foot() -> None:
    sway = _sway(TIMES)
    foot = np.array([820.0, 610.0]) + sway
    hips = _hips(TIMES) + sway
    motion = still_joint_motion(TIMES, foot[None], hips[None])
    # The foot's deviation from its median: the sway less its median. A running median over
    # 0.5 s (5 frames) of a sway this slow is the sway itself but at its turning points, where
    # it flattens by at most 6 px x (1 - cos(2 pi 0.25 s / 9 s)) = 0.09 px.
    expected = sway - np.median(sway, axis=0)
    assert_allclose(motion[0], expected, atol=0.1)


def test_a_foot_that_moves_with_the_hips_is_no_reference() -> None:
    hips = _hips(TIMES)
    heel = np.array([820.0, 610.0]) + 0.1 * (hips - hips[0])  # a heel that lifts with every push
    assert still_joint_motion(TIMES, heel[None], hips[None]) is None


def test_a_foot_seen_in_too_few_frames_gives_no_reference() -> None:
    foot = np.full((1, TIMES.size, 2), np.nan)
    foot[0, :9] = [820.0, 610.0]
    assert still_joint_motion(TIMES, foot, _hips(TIMES)[None]) is None


def test_it_refuses_arrays_of_different_shapes() -> None:
    with pytest.raises(ValueError, match=r"must both be \(n_views, 280, 2\)"):
        still_joint_motion(TIMES, np.zeros((2, TIMES.size, 2)), np.zeros((1, TIMES.size, 2)))


def _swayed(bundle: Path, out: Path, view: str) -> Path:
    """A copy of ``bundle`` whose ``view`` sways as a whole: every keypoint shifted by :func:`_sway`."""
    shutil.copytree(bundle, out)
    path = out / "keypoints.csv"
    with path.open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    for row in rows:
        if row["view"] == view:
            dx, dy = _sway(np.array([float(row["time_s"])]))[0]
            row["x_px"], row["y_px"] = f"{float(row['x_px']) + dx:.2f}", f"{float(row['y_px']) + dy:.2f}"
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return out


def _error_against_truth(bundle: Path, truth: Truth, relative: str) -> tuple[float, float | None]:
    """RMS of the camera-only track against the true sled, as a share of the true travel; the motion taken out."""
    kinematics = estimate_kinematics(load_bundle(bundle))
    series = truth.series(relative)
    true = np.interp(kinematics.track.time_s, series[:, 0], series[:, 1])
    error = float(np.sqrt(np.mean((kinematics.track.smoothed_m - true) ** 2)) / np.ptp(true))
    return error, kinematics.shared_motion_px


def test_a_swaying_camera_costs_the_track_little(tmp_path: Path) -> None:
    generate_cohort(tmp_path / "cohort", seed=5, spec=CohortSpec.small(), family="tuning")
    truth = Truth.read(tmp_path / "cohort")
    bundles = sorted((tmp_path / "cohort").glob("P01/week0*/*"))[:12]
    steady, swayed, reported = [], [], []
    for k, bundle in enumerate(bundles):
        relative = str(bundle.relative_to(tmp_path / "cohort"))
        steady.append(_error_against_truth(bundle, truth, relative)[0])
        error, removed = _error_against_truth(_swayed(bundle, tmp_path / f"swayed{k}", "left"), truth, relative)
        swayed.append(error)
        reported.append(removed)
    # Over these 12 trials the track misses the sled by 3.4 % of the travel; with one view swaying
    # 6 px, 3.9 % (5.3 % when the sway is left in). The foot's own noise through the running
    # median (about 2 px a view here) is what remains. One point of slack.
    assert np.mean(swayed) < np.mean(steady) + 0.01
    # The result says so: the sway's RMS over the two views is 3.4 px (4.7 px in the swaying one),
    # plus the simulator's own drift and the foot's noise: 3.9-4.6 px in these 12 trials.
    removed = [r for r in reported if r is not None]
    assert len(removed) >= 10 and 3.0 < np.mean(removed) < 6.0
