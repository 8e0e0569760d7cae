"""The resting foot as a second still reference, where it stands on the floor instead of riding the seat."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
from numpy.testing import assert_allclose, assert_array_equal

from estimation import estimate_kinematics, load_bundle
from estimation.methods import default
from estimation.still_reference import fast_motion, shared_part, still_joint_motion, still_reference
from estimation.tools.truth import Truth
from synth import CohortSpec, generate_cohort
from synth.families import HELD_OUT
from tests.test_still_reference import TIMES, _hips, _sway


def _two_still_feet(rng: np.random.Generator, n: int, own_px: float) -> tuple[np.ndarray, ...]:
    """Frame times, two still feet and a hip's residuals across its track sharing 1.5 px of per-frame jitter."""
    times = 0.125 * np.arange(n)
    shared = rng.normal(0, 1.5, (n, 2))
    working = np.array([820.0, 610.0]) + shared + rng.normal(0, own_px, (n, 2))
    resting = np.array([700.0, 650.0]) + shared + rng.normal(0, own_px, (n, 2))
    residual = shared + rng.normal(0, own_px, (n, 2))
    return times, working[None], resting[None], residual[None]


def test_a_second_still_foot_raises_the_share_taken_out() -> None:
    times, working, resting, residual = _two_still_feet(np.random.default_rng(11), 4000, 1.5)
    hips = np.column_stack([600.0 + 36.0 * (1 - np.cos(2 * math.pi * times / 2.5)), np.full(times.size, 450.0)])
    across = np.broadcast_to([0.0, 1.0], (1, times.size, 2))
    gains = []
    for candidates in ([working], [working, resting]):
        reference = still_reference(times, candidates, hips[None]).pixels
        fast = fast_motion(reference, np.zeros(reference.shape))
        gains.append(float(np.median(shared_part(fast, [residual], [across])[0] / fast[0])))
    # The Wiener gain of the shared part (1.5 px) given one foot with 1.5 px of its own noise is
    # 1.5^2 / (1.5^2 + 1.5^2) = 0.5. The two feet's mean has own noise of variance 1.5^2 / 2, plus a
    # quarter of the running median (9 frames) of their difference, which is independent of their
    # sum: (pi / 2) 2 (1.5^2) / 9 = 0.35 (1.5^2). So 1 / (1 + 0.5 + 0.35 / 4) = 0.63, against 2/3
    # without the median. Each is read off 4000 frames with a standard error of about 0.013: 0.04
    # is three of them.
    assert_allclose(gains, [0.5, 0.63], atol=0.04)


def test_the_second_foot_follows_the_first_where_either_was_seen() -> None:
    sway = _sway(TIMES)
    working, resting = np.array([820.0, 610.0]) + sway, np.array([700.0, 650.0]) + sway
    working[0::5], resting[0::3] = np.nan, np.nan
    found = still_reference(TIMES, [working[None], resting[None]], _hips(TIMES)[None])
    assert found.kept == (0, 1)
    reference = found.pixels
    # Without noise both feet show the sway, less medians over different frames. The second is
    # re-centred on the first by the running median of their difference (a constant here), so
    # the reference is the working foot's deviation wherever either foot was seen.
    expected = sway - np.nanmedian(working - [820.0, 610.0], axis=0)
    seen = np.isfinite(working[:, 0]) | np.isfinite(resting[:, 0])
    assert_allclose(reference[0][seen], expected[seen], atol=1e-9)
    assert np.all(np.isnan(reference[0][~seen]))


def test_a_resting_foot_moved_mid_recording_does_not_move_the_reference() -> None:
    rng = np.random.default_rng(13)
    sway = _sway(TIMES)
    working = np.array([820.0, 610.0]) + sway + rng.normal(0, 1.0, (TIMES.size, 2))
    moved = np.where(TIMES[:, None] > 17.0, [30.0, -12.0], 0.0)  # the patient shifts the resting foot
    resting = np.array([700.0, 650.0]) + sway + rng.normal(0, 1.0, (TIMES.size, 2)) + moved
    hips = _hips(TIMES)[None]
    slow = still_joint_motion(TIMES, still_reference(TIMES, [working[None], resting[None]], hips).pixels, hips)
    error = slow[0] - (sway - np.median(sway, axis=0))
    # Measured 0.61 px RMS (the working foot alone: 0.57; the same feet without the move: 0.55):
    # the feet's noise through the running medians. Had the move leaked into the mean, half of its
    # 32 px over half the recording would read about 11 px.
    assert np.sqrt(np.mean((error - np.median(error, axis=0)) ** 2)) < 1.0


def test_a_resting_foot_that_rides_the_seat_is_left_out() -> None:
    hips = _hips(TIMES)
    working = np.array([820.0, 610.0]) + _sway(TIMES)
    riding = hips + np.array([90.0, 160.0])
    found = still_reference(TIMES, [working[None], riding[None]], hips[None])
    # The working foot alone, as given: a machine whose seat carries the resting foot keeps its track.
    assert found.kept == (0,)
    assert_array_equal(found.pixels, working[None])
    assert still_reference(TIMES, [riding[None]], hips[None]) is None


def _acceleration_error(bundle: Path, truth: Truth, relative: str) -> tuple[float, tuple[str, ...]]:
    """RMS of the camera-only acceleration against the true sled's (m/s^2), and the still joints it read."""
    kinematics = estimate_kinematics(load_bundle(bundle))
    track, series = kinematics.track, truth.series(relative)
    true = np.gradient(np.gradient(series[:, 1], series[:, 0]), series[:, 0])
    error = float(np.sqrt(np.mean((track.acceleration_mps2 - np.interp(track.time_s, series[:, 0], true)) ** 2)))
    return error, kinematics.shared_motion_joints


def test_a_resting_foot_on_the_floor_steadies_the_acceleration(tmp_path: Path, monkeypatch) -> None:
    """The held-out family (a view's joints share half their jitter) with the resting foot on the floor."""
    floor = replace(HELD_OUT, resting_foot_on_floor=True)
    generate_cohort(tmp_path / "cohort", seed=5, spec=CohortSpec.small(), family=floor)
    truth = Truth.read(tmp_path / "cohort")
    bundles = sorted((tmp_path / "cohort").glob("P0*/week0*/*"))[:16]
    relative = [str(b.relative_to(tmp_path / "cohort")) for b in bundles]
    read = [_acceleration_error(b, truth, r) for b, r in zip(bundles, relative, strict=True)]
    both = np.array([error for error, _ in read])
    monkeypatch.setattr(default.DefaultMethod, "_resting_foot", staticmethod(lambda data: {}))
    alone = np.array([_acceleration_error(b, truth, r)[0] for b, r in zip(bundles, relative, strict=True)])
    # The result names the feet it read: both, in every trial whose shared motion was taken out.
    named = [joints for _, joints in read if joints]
    assert len(named) >= 12 and all(set(joints) == {"ankle_left", "ankle_right"} for joints in named)
    # Measured: the acceleration misses the sled's by 0.556 m/s^2 RMS with both feet against 0.563
    # with the working foot alone, better in 14 of the 16 trials (seed 6: 0.540 against 0.547, 14).
    # Most of that error is what 8-Hz frames cannot hold; the feet share only the jitter's part.
    # Three trials of slack for other platforms' round-off.
    assert np.mean(both) < np.mean(alone)
    assert np.sum(both < alone) >= 11
