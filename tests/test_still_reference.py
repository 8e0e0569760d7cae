"""The image motion a view's keypoints share, read off the still working foot."""

from __future__ import annotations

import csv
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from estimation import estimate_kinematics, load_bundle, still_reference
from estimation.methods import default
from estimation.robust import without_jumps
from estimation.still_reference import fast_motion, shared_part, still_joint_motion
from estimation.tools.truth import Truth
from synth import CohortSpec, generate_cohort
from tests.relabel import other_side, relabelled_copy, track_error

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


def test_it_misses_the_frames_where_a_detector_swapped_the_feet() -> None:
    rng = np.random.default_rng(3)
    foot = np.array([820.0, 610.0]) + _sway(TIMES) + rng.normal(0.0, 2.0, (TIMES.size, 2))
    observed = foot.copy()
    # The ankle placed on the other foot, 94 px away, for 0.75 s: once mid-trial, once at the start.
    swapped = ((TIMES >= 12.0) & (TIMES < 12.75)) | (TIMES < 0.75)
    observed[swapped] += [-30.0, 89.0]
    kept = without_jumps(TIMES, observed[None])[0]
    assert np.all(np.isnan(kept[swapped]))
    # 2 px of jitter: the cut-off is 5 sigmas, about 10 px. The sway lags a 3-s running median by
    # under 1 px (6 px x (1 - cos 30 deg) at its turning points), and a Gaussian frame lies past
    # 5 sigmas once in 270,000: every other frame is kept as it was.
    assert_array_equal(kept[~swapped], observed[~swapped])


def test_a_foot_moved_once_is_followed_not_missed() -> None:
    rng = np.random.default_rng(4)
    foot = np.array([820.0, 610.0]) + rng.normal(0.0, 2.0, (TIMES.size, 2))
    foot[TIMES >= 17.0] += [25.0, -10.0]
    kept = without_jumps(TIMES, foot[None])[0]
    # The running median switches sides at the step itself; the frames just beside it are measured
    # from a median of the few on their own side of the window's middle: one frame of slack.
    assert np.sum(np.isnan(kept[:, 0])) <= 1


def test_a_foot_seen_without_noise_keeps_its_sway() -> None:
    foot = np.array([820.0, 610.0]) + _sway(TIMES)
    # Its robust sigma would be a fraction of a pixel. Near the ends the running median is
    # one-sided and lags the sway by up to 3 px (4.2 px/s for 0.75 s); the sigma's floor of 1 px
    # keeps that inside the cut-off of 5 px.
    assert_array_equal(without_jumps(TIMES, foot[None])[0], foot)


def _jittered_view(rng: np.random.Generator, n: int, shared_px: float, own_px: float) -> tuple[np.ndarray, ...]:
    """A still foot and a hip's residuals across its track (image y) that share per-frame jitter.

    Both carry the same jitter of ``shared_px`` per axis and their own of ``own_px``; the foot
    has no slow motion, so its slow motion is zero and its fast motion all of its deviation.
    """
    shared = rng.normal(0, shared_px, (n, 2))
    foot = np.array([820.0, 610.0]) + shared + rng.normal(0, own_px, (n, 2))
    residual = shared + rng.normal(0, own_px, (n, 2))
    across = np.broadcast_to([0.0, 1.0], (n, 2))
    return foot[None], np.zeros((1, n, 2)), residual[None], across[None]


def test_it_takes_out_the_jitter_a_view_shares_with_the_foot() -> None:
    foot, slow, residual, across = _jittered_view(np.random.default_rng(3), 4000, 1.5, 1.5)
    fast = fast_motion(foot, slow)
    assert_allclose(fast[0], foot[0] - np.median(foot[0], axis=0), rtol=1e-12)
    jitter = shared_part(fast, [residual], [across])
    # The Wiener gain of the shared part given the foot is 1.5^2 / (1.5^2 + 1.5^2) = 0.5; over
    # 4000 frames the least-squares gain has a standard error of about 0.014: 0.05 is 3.5 of them.
    gain = np.median(jitter[0] / fast[0])
    assert_allclose(jitter[0], gain * fast[0], rtol=1e-9)
    assert abs(gain - 0.5) < 0.05
    # What remains of the hip's residual is its own noise and half the shared jitter less half
    # the foot's own: variance 1.5^2 (1 + 1/4 + 1/4) = 3.4 against 4.5 before (0.75 of it).
    left = residual[0] - jitter[0]
    assert np.var(left[:, 1]) < 0.8 * np.var(residual[0][:, 1])


def test_a_view_whose_joints_share_nothing_with_the_foot_keeps_them() -> None:
    foot, slow, residual, across = _jittered_view(np.random.default_rng(4), 4000, 0.0, 1.5)
    fast = fast_motion(foot, slow)
    jitter = shared_part(fast, [residual], [across])
    # The gain's estimate is 0 +- 0.016 (clipped at 0): at most 0.05 of the foot's jitter moves the hip.
    assert np.all(np.abs(jitter[0]) <= 0.05 * np.abs(fast[0]) + 1e-12)


def test_a_sway_far_above_the_foots_noise_is_taken_out_whole() -> None:
    sway = _sway(TIMES)
    rng = np.random.default_rng(9)
    foot = np.array([820.0, 610.0]) + sway + rng.normal(0, 1.0, (TIMES.size, 2))
    slow = still_joint_motion(TIMES, foot[None], _hips(TIMES)[None])
    residual = sway - np.median(sway, axis=0) + rng.normal(0, 1.0, (TIMES.size, 2))
    scaled = shared_part(slow, [residual[None]], [np.broadcast_to([0.0, 1.0], (1, TIMES.size, 2))])
    # The median of 5 frames keeps 0.6 px of the foot's 1-px noise against the sway's 2.15 px RMS
    # across (3 px cos): a Wiener gain of 2.15^2 / (2.15^2 + 0.6^2) = 0.93, read off 280 frames
    # with a standard error of about 0.03 (it reads 0.88). One gain per view, at least 0.8.
    gains = scaled[0] / np.where(slow[0] == 0, np.nan, slow[0])
    assert_allclose(gains[np.isfinite(gains)], np.nanmedian(gains), rtol=1e-9)
    assert 0.8 < np.nanmedian(gains) <= 1.0


def test_frames_without_the_foot_take_nothing_out() -> None:
    foot, slow, residual, across = _jittered_view(np.random.default_rng(5), 400, 1.5, 1.5)
    foot[0, ::7] = np.nan
    jitter = shared_part(fast_motion(foot, slow), [residual], [across])
    assert_array_equal(jitter[0, ::7], 0.0)
    assert np.all(jitter[0, 1::7] != 0.0)


def test_the_shared_part_refuses_arrays_of_other_shapes() -> None:
    foot, slow, residual, across = _jittered_view(np.random.default_rng(6), 40, 1.5, 1.5)
    with pytest.raises(ValueError, match="must match"):
        fast_motion(foot, slow[:, :20])
    with pytest.raises(ValueError, match=r"shaped as the motion \(1, 40, 2\)"):
        shared_part(slow, [residual[:, :20]], [across])


def _shifted_copy(bundle: Path, out: Path, shift) -> Path:
    """A copy of ``bundle`` with every keypoint row moved by ``shift(row)`` pixels (``(dx, dy)``)."""
    shutil.copytree(bundle, out)
    path = out / "keypoints.csv"
    with path.open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    for row in rows:
        dx, dy = shift(row)
        row["x_px"], row["y_px"] = f"{float(row['x_px']) + dx:.2f}", f"{float(row['y_px']) + dy:.2f}"
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return out


def _swayed(bundle: Path, out: Path, view: str) -> Path:
    """A copy of ``bundle`` whose ``view`` sways as a whole: every keypoint shifted by :func:`_sway`."""
    return _shifted_copy(
        bundle, out, lambda row: _sway(np.array([float(row["time_s"])]))[0] if row["view"] == view else (0.0, 0.0)
    )


def _error_against_truth(bundle: Path, truth: Truth, relative: str) -> tuple[float, float | None]:
    """RMS of the camera-only track against the true sled, as a share of the true travel; the motion taken out."""
    kinematics = estimate_kinematics(load_bundle(bundle))
    return track_error(kinematics, truth, relative), kinematics.shared_motion_px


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


def _shaken(bundle: Path, out: Path, rng: np.random.Generator, px: float) -> Path:
    """A copy of ``bundle`` whose every view jitters as a whole: one ``px``-per-axis shift per view and frame."""
    shifts: dict[tuple[str, str], np.ndarray] = {}
    return _shifted_copy(bundle, out, lambda row: shifts.setdefault((row["view"], row["time_s"]), rng.normal(0, px, 2)))


def _acceleration_error(bundle: Path, truth: Truth, relative: str) -> float:
    """RMS of the camera-only acceleration against the true sled's (m/s^2), from the truth's 50-Hz series."""
    track = estimate_kinematics(load_bundle(bundle)).track
    series = truth.series(relative)
    true = np.gradient(np.gradient(series[:, 1], series[:, 0]), series[:, 0])
    return float(np.sqrt(np.mean((track.acceleration_mps2 - np.interp(track.time_s, series[:, 0], true)) ** 2)))


def test_a_view_that_jitters_as_a_whole_costs_the_acceleration_less(tmp_path: Path, monkeypatch) -> None:
    generate_cohort(tmp_path / "cohort", seed=5, spec=CohortSpec.small(), family="tuning")
    truth = Truth.read(tmp_path / "cohort")
    bundles = sorted((tmp_path / "cohort").glob("P01/week0*/*"))[:12]
    rng = np.random.default_rng(8)
    # A top-down detector's person box that jitters shifts every keypoint of a view together.
    shaken = [_shaken(b, tmp_path / f"shaken{k}", rng, 3.0) for k, b in enumerate(bundles)]
    relative = [str(b.relative_to(tmp_path / "cohort")) for b in bundles]
    corrected = [_acceleration_error(b, truth, r) for b, r in zip(shaken, relative, strict=True)]
    monkeypatch.setattr(default, "fast_motion", lambda still, slow: np.zeros(still.shape))
    slow_only = [_acceleration_error(b, truth, r) for b, r in zip(shaken, relative, strict=True)]
    # Measured: with 3 px of whole-view jitter the acceleration misses the sled's by 0.50 m/s^2 RMS
    # with the jitter taken out and 0.56 with the slow motion alone (0.89 of it), better in all 12
    # trials. The bounds leave half the gain and four trials of slack for other platforms' round-off.
    assert np.mean(corrected) < 0.95 * np.mean(slow_only)
    assert np.sum(np.array(corrected) < np.array(slow_only)) >= 8


def _feet_swapped(bundle: Path, out: Path, leg: str) -> Path:
    """A copy of ``bundle`` whose two ankles swap labels in both views for 0.75 s of every 10 s."""
    feet = (f"ankle_{leg}", other_side(f"ankle_{leg}"))

    def label(time_s: float, joint: str) -> str:
        return other_side(joint) if joint in feet and (time_s + 5.0) % 10.0 < 0.75 else joint

    return relabelled_copy(bundle, out, label)


def test_a_detector_that_swaps_the_feet_costs_the_track_little(tmp_path: Path, monkeypatch) -> None:
    generate_cohort(tmp_path / "cohort", seed=5, spec=CohortSpec.small(), family="held_out")
    truth = Truth.read(tmp_path / "cohort")
    bundles = sorted((tmp_path / "cohort").glob("P01/week0*/*"))[:12]
    relative = [str(b.relative_to(tmp_path / "cohort")) for b in bundles]
    clean = [_error_against_truth(b, truth, r)[0] for b, r in zip(bundles, relative, strict=True)]
    swapped = [_feet_swapped(b, tmp_path / f"swapped{k}", load_bundle(b).trial.leg) for k, b in enumerate(bundles)]
    gated = [_error_against_truth(b, truth, r)[0] for b, r in zip(swapped, relative, strict=True)]
    monkeypatch.setattr(still_reference, "without_jumps", lambda times, still: np.array(still, dtype=float))
    ungated = [_error_against_truth(b, truth, r)[0] for b, r in zip(swapped, relative, strict=True)]
    # Measured over these 12 camera-only tracks: 10.65 % of the travel clean, 10.63 % with the
    # feet swapped, 12.07 % with the swapped frames left in the still reference (better in 11 of
    # 12). The bounds leave half the gap and a tenth of a point for other platforms' round-off.
    assert np.mean(gated) < np.mean(clean) + 0.001
    assert np.mean(gated) < np.mean(ungated) - 0.007
