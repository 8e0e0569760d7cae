"""The rail's depth from the camera: its standard error from the foot's drift, and the machine's prior."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from numpy.testing import assert_allclose

from estimation import build_result, estimate_kinematics, load_bundle
from estimation.calibrate import leave_one_patient_out
from estimation.io.calibration import Camera
from estimation.rail_depth import RailDepth, depth_gain, depth_prior, drift_mean_error_px, rail_depth
from estimation.smoothing import Track
from tests.test_calibrate import _sample


def _drift(rng: np.random.Generator, times: np.ndarray, *, sigma: float, tau: float, nugget: float) -> np.ndarray:
    """A first-order Gauss-Markov drift of stationary spread ``sigma`` and time constant ``tau``, plus white noise."""
    keep = np.exp(-np.diff(times, prepend=times[0]) / tau)
    x = np.empty(times.size)
    x[0] = rng.normal(0, sigma)
    for k in range(1, times.size):
        x[k] = keep[k] * x[k - 1] + rng.normal(0, sigma * math.sqrt(1 - keep[k] ** 2))
    return x + rng.normal(0, nugget, times.size)


def test_it_reads_the_spread_of_a_drifts_mean_over_a_recording() -> None:
    rng = np.random.default_rng(12)
    times = np.arange(0.0, 35.0, 0.125)
    series = [_drift(rng, times, sigma=2.5, tau=4.0, nugget=1.0) for _ in range(300)]
    means = np.array([s.mean() for s in series])
    estimates = np.array([drift_mean_error_px(times, s - np.median(s)) for s in series])
    # The truth: the spread of 300 recordings' means, 2.5 sqrt(2 tau / T) ~ 1.2 px (measured 1.17, its
    # own sampling error ~4 %). One recording holds about nine time constants, so each estimate of the
    # sill and tau is loose, but their median is within a fifth of the truth (measured 1.08 px); read
    # off the series' own spread, the drift's time constant ignored, it would be 0.16 px.
    assert np.median(estimates) == pytest.approx(np.std(means), rel=0.2)


def test_a_still_foot_with_white_noise_only_gives_the_mean_of_white_noise() -> None:
    rng = np.random.default_rng(3)
    times = np.arange(0.0, 35.0, 0.125)
    estimates = [drift_mean_error_px(times, rng.normal(0, 2.0, times.size)) for _ in range(100)]
    # White noise of 2 px over 280 frames: a mean within 2 / sqrt(280) = 0.12 px; the fit can take a
    # little of the noise for a short drift, so the bound is loose upwards (measured 0.13 px).
    assert 0.9 * 2.0 / math.sqrt(times.size) < np.median(estimates) < 1.5 * 2.0 / math.sqrt(times.size)


def test_it_needs_enough_frames_of_the_foot() -> None:
    with pytest.raises(ValueError, match="at least 40 samples"):
        drift_mean_error_px(np.arange(10.0), np.zeros(10))


def _rig(baseline_m: float = 0.12) -> list[Camera]:
    matrix = np.array([[700.0, 0, 640], [0, 700.0, 360], [0, 0, 1]])
    left = Camera("left", matrix, np.zeros(5), np.eye(3), np.zeros(3), (1280, 720))
    right = Camera("right", matrix, np.zeros(5), np.eye(3), np.array([-baseline_m, 0.0, 0.0]), (1280, 720))
    return [left, right]


def test_the_depth_is_the_lines_distance_and_its_error_the_drifts_over_the_disparity() -> None:
    cameras = _rig()
    times = np.arange(0.0, 35.0, 0.125)
    # Two rail lines 4.0 and 4.2 m from the first camera (origins anywhere along them).
    lines = [
        (np.array([0.3, 0.0, 4.0]), np.array([1.0, 0.0, 0.0])),
        (np.array([0.0, -1.5, 4.2]), np.array([0.0, 1.0, 0.0])),
    ]
    rng = np.random.default_rng(5)
    disparity_noise = _drift(rng, times, sigma=2.5, tau=4.0, nugget=1.0)
    foot = np.zeros((2, times.size, 2))
    foot[0] = [700.0, 400.0]
    foot[1, :, 0], foot[1, :, 1] = 700.0 - 700.0 * 0.12 / 4.1 - disparity_noise, 400.0
    depth = rail_depth(cameras, lines, times, foot)
    assert depth.depth_m == pytest.approx(4.1, abs=1e-12)
    # dZ = Z^2 dd / (f B): the drift's own estimate of its mean's error, at 4.1 m and 700 px x 0.12 m.
    # The disparity's constant rounds the series differently, and the variogram's least squares
    # stops within its own tolerance: 1e-4 relative.
    expected = 4.1**2 * drift_mean_error_px(times, disparity_noise - np.median(disparity_noise)) / (700.0 * 0.12)
    assert depth.standard_error_m == pytest.approx(expected, rel=1e-4)


def test_a_foot_seen_too_rarely_gives_no_depth() -> None:
    times = np.arange(0.0, 35.0, 0.125)
    foot = np.full((2, times.size, 2), np.nan)
    foot[:, :30] = 500.0
    assert rail_depth(_rig(), [(np.array([0, 0, 4.0]), np.array([1.0, 0, 0]))], times, foot) is None


def test_trials_that_spread_no_more_than_their_errors_shrink_to_the_mean() -> None:
    rng = np.random.default_rng(9)
    # One camera position (4 m), 400 trials each read with a 0.3-m error that it knows.
    depths = [RailDepth(4.0 + rng.normal(0, 0.3), 0.3) for _ in range(400)]
    mean, spread = depth_prior(depths)
    # The median of 400 readings: within 3 standard errors (1.25 x 0.3 / 20 = 0.019 m). The robust
    # variance less the errors' is zero within its sampling error (0.3^2 x ~0.1): the spread is
    # under a third of the errors.
    assert mean == pytest.approx(4.0, abs=0.06)
    assert spread < 0.1
    for depth in depths[:5]:
        weight = spread**2 / (spread**2 + 0.09)
        posterior = mean + weight * (depth.depth_m - mean)
        assert depth_gain(depth, mean_m=mean, spread_m=spread) == pytest.approx(posterior / depth.depth_m, rel=1e-12)


def test_trials_whose_camera_moved_keep_their_own_depth() -> None:
    rng = np.random.default_rng(10)
    # The camera put back 3-5 m from the rail each time, each reading good to 2 cm.
    depths = [RailDepth(rng.uniform(3.0, 5.0), 0.02) for _ in range(200)]
    mean, spread = depth_prior(depths)
    # A uniform spread of 2 m has a standard deviation of 0.58 m; the errors take 0.0004 m^2 of it.
    assert spread == pytest.approx(2.0 / math.sqrt(12), rel=0.2)
    for depth in depths[:5]:
        # Weight 0.999: the posterior moves a trial by a thousandth of its distance from the mean.
        assert depth_gain(depth, mean_m=mean, spread_m=spread) == pytest.approx(1.0, abs=2e-3)


def test_no_depth_or_no_prior_leaves_the_track_alone() -> None:
    assert depth_gain(None, mean_m=4.0, spread_m=0.0) == 1.0
    assert depth_gain(RailDepth(4.4, 0.3), mean_m=None, spread_m=None) == 1.0
    assert depth_prior([RailDepth(4.0, 0.1)] * 2) is None
    # A prior of no spread: the posterior is the mean, the gain the mean over the reading.
    assert depth_gain(RailDepth(4.4, 0.3), mean_m=4.0, spread_m=0.0) == pytest.approx(4.0 / 4.4, rel=1e-12)


def _scaled(track: Track, factor: float) -> Track:
    return Track(track.time_s, *(factor * v for v in (track.displacement_m, track.smoothed_m,
                                                       track.velocity_mps, track.acceleration_mps2)))  # fmt: skip


def test_the_calibration_scales_each_trial_to_the_machines_depth_before_its_gain() -> None:
    # Each patient's three trials read the rail at 3.6, 4.0 and 4.4 m, where it lies at 4.0 m: a
    # disparity bias scales each track by its reading over the truth. Their errors (0.6 m) explain
    # the spread, so every other patient's median (4.0 m) is the depth, and each track is brought to
    # the sled's own travel: the gain that is left is 1.
    samples = []
    for p in range(5):
        for k, reading in enumerate((3.6, 4.0, 4.4)):
            sample = _sample(f"P{p}", k, lag=0.0, gain=1.0, peak_gain=1.25)
            samples.append(
                replace(sample, track=_scaled(sample.track, reading / 4.0), rail_depth=RailDepth(reading, 0.6))
            )
    fitted = leave_one_patient_out(samples, {f"P{p}" for p in range(5)})
    assert len(fitted) == 5
    for patient, machine in fitted.items():
        assert machine.rail_depth_m == pytest.approx(4.0, abs=1e-12)
        assert machine.rail_depth_spread_m == 0.0
        assert machine.track_gain == pytest.approx(1.0, rel=0.005)
        for sample in (s for s in samples if s.patient == patient):
            scale = depth_gain(sample.rail_depth, mean_m=machine.rail_depth_m, spread_m=machine.rail_depth_spread_m)
            track = sample.track.corrected(gain=machine.track_gain * scale)
            assert_allclose(track.smoothed_m, sample.displacement_m, atol=0.005 * np.ptp(sample.displacement_m))


def test_a_trial_reads_its_depth_and_the_result_takes_the_machines(trial_bundle) -> None:
    data = load_bundle(trial_bundle)
    kin = estimate_kinematics(data)
    depth = kin.rail_depth
    # The synthetic rig puts the hips 3.8-4.2 m from the camera: a reading within a metre of that,
    # with an error under half a metre (a few pixels of drift at 21 px of disparity).
    assert 3.0 < depth.depth_m < 5.0 and 0.0 < depth.standard_error_m < 0.5
    plain = build_result(data, kin, machine=data.trial.machine)
    # A machine whose trials all read the rail 10 % deeper and spread no more than their errors:
    # this trial's track is taken to that depth, 1.1 times as long.
    deeper = replace(data.trial.machine, rail_depth_m=1.1 * depth.depth_m, rail_depth_spread_m=0.0)
    moved = build_result(data, kin, machine=deeper)
    before = np.array(plain["displacement"]["estimated_m"], dtype=float)
    after = np.array(moved["displacement"]["estimated_m"], dtype=float)
    # The document rounds positions to 0.01 mm.
    assert_allclose(after, 1.1 * before, atol=1.1e-5)
    assert np.ptp(after) > 0.2
