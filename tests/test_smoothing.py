"""The P-spline track (`estimation/smoothing.py`): its locally adaptive penalty and its acceleration near the ends."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.linalg import cho_factor

from estimation import smoothing
from estimation._pspline import PSplineFit, local_penalty_weights
from estimation.smoothing import _edge_shrinkage, spline_track


class TestEdgeShrinkage:
    def test_it_leaves_an_acceleration_of_uniform_variance_alone(self) -> None:
        acceleration = np.sin(np.linspace(0.0, 6.0, 50))
        assert_allclose(_edge_shrinkage(acceleration, np.full(50, 0.01)), acceleration, rtol=0, atol=0)

    def test_it_weighs_each_sample_by_the_wiener_weight_of_its_excess_variance(self) -> None:
        # Analytic case: mean square 1, median variance 0.1, so S = 0.9; the sample of variance 1.9
        # is weighted (0.9 + 0.1) / (0.9 + 1.9) = 1 / 2.8, those at or below the median by 1.
        acceleration = np.array([1.0, -1.0, 1.0, -1.0, 1.0])
        variance = np.array([1.9, 0.1, 0.1, 0.05, 0.1])
        expected = acceleration * np.array([1 / 2.8, 1, 1, 1, 1])
        assert_allclose(_edge_shrinkage(acceleration, variance), expected, rtol=1e-12)

    def test_it_returns_a_zero_acceleration_unchanged(self) -> None:
        assert_allclose(_edge_shrinkage(np.zeros(4), np.zeros(4)), np.zeros(4), atol=0)


def _acceleration_errors(seeds: int) -> tuple[float, float]:
    """RMS acceleration error (m/s^2) against the analytic truth: first and last 0.25 s, and the middle.

    An 8-Hz track (jittered frame times, 4 mm of noise, as the synthetic cohorts' keypoints give
    after the rail fit) of ``x = 0.15 (1 - cos(w t))``, 2.5-s period, 20.3 s: the recording ends
    mid-repetition, where the true acceleration is not zero. The penalty is the uniform one: the
    shrinkage acts on any fit, and a steady sinusoid is where one penalty fits the whole recording.
    """
    omega = 2 * np.pi / 2.5
    edges, middles = [], []
    for seed in range(seeds):
        rng = np.random.default_rng(seed)
        times = np.sort(np.arange(0.0, 20.3, 0.125) + rng.uniform(-0.01, 0.01, 163))
        times[0] = 0.0
        position = 0.15 * (1 - np.cos(omega * times)) + rng.normal(0.0, 0.004, times.size)
        track = spline_track(
            times, position, np.ones_like(times), window=(0.0, float(times[-1])), zero_at=0.0, adaptive_rounds=0
        )
        error = track.acceleration_mps2 - 0.15 * omega**2 * np.cos(omega * track.time_s)
        t = track.time_s
        edges.append(error[(t < 0.25) | (t > t[-1] - 0.25)])
        middles.append(error[(t > 2.0) & (t < t[-1] - 2.0)])
    return (
        float(np.sqrt(np.mean(np.concatenate(edges) ** 2))),
        float(np.sqrt(np.mean(np.concatenate(middles) ** 2))),
    )


def test_it_shrinks_the_acceleration_where_the_ends_leave_it_free(monkeypatch: pytest.MonkeyPatch) -> None:
    """Against the truth, with and without the shrinkage, over 40 seeded tracks.

    Measured (knots every 0.15 s): the ends' RMS error 0.99 m/s^2 with it against 1.69 without (the
    true acceleration there reaches 0.95); the middle 0.0282 against 0.0283. The bounds leave room
    for BLAS rounding and would fail if the shrinkage stopped acting at the ends (ratio 1) or reached
    the middle.
    """
    shrunk_edge, shrunk_middle = _acceleration_errors(40)
    monkeypatch.setattr(smoothing, "_edge_shrinkage", lambda acceleration, variance: acceleration)
    plain_edge, plain_middle = _acceleration_errors(40)
    assert shrunk_edge < 0.8 * plain_edge
    assert shrunk_middle == pytest.approx(plain_middle, rel=0.02)


class TestLocalPenaltyWeights:
    def test_it_weighs_each_difference_by_the_inverse_of_its_posterior_second_moment(self) -> None:
        # Analytic case: first differences of c = (0, 1, 3, 3) are (1, 2, 0); with a normal matrix
        # F = I each difference's posterior variance is scale^2 (D D^T)_jj = 0.25 x 2. Second
        # moments 1.5, 4.5, 0.5, mean 13/6: weights (13/6) / moment, no running mean (width 1).
        fit = PSplineFit(np.array([0.0, 1.0, 3.0, 3.0]), 1.0, 2.0, 0.5, cho_factor(np.eye(4)))
        difference = np.diff(np.eye(4), axis=0)
        weights = local_penalty_weights(fit, difference, width=1)
        assert_allclose(weights, (13 / 6) / np.array([1.5, 4.5, 0.5]), rtol=1e-12)

    def test_a_running_mean_spreads_the_moments_over_the_width(self) -> None:
        fit = PSplineFit(np.array([0.0, 1.0, 3.0, 3.0]), 1.0, 2.0, 0.5, cho_factor(np.eye(4)))
        difference = np.diff(np.eye(4), axis=0)
        # Width 3 with the ends held: (1.5 + 1.5 + 4.5) / 3, (1.5 + 4.5 + 0.5) / 3, (4.5 + 0.5 + 0.5) / 3.
        local = np.array([7.5, 6.5, 5.5]) / 3
        assert_allclose(local_penalty_weights(fit, difference, width=3), local.mean() / local, rtol=1e-12)


def _slam_and_pause(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """8-Hz frames (4 mm of noise) of pushes over 1.2 s, returns slammed in 0.4 s, 2-s pauses at each end.

    Minimum-jerk strokes of 0.25 m (Flash & Hogan 1985): position ``s (10 u^3 - 15 u^4 + 6 u^5)``
    over a stroke of duration ``d``, acceleration ``s / d^2 (60 u - 180 u^2 + 120 u^3)``. Returns
    frame times, noisy positions, and the grid's true acceleration (0.05 s, the track's grid).
    """

    def stroke(t: np.ndarray, start: float, duration: float, size: float) -> tuple[np.ndarray, np.ndarray]:
        u = np.clip((t - start) / duration, 0.0, 1.0)
        inside = (t > start) & (t < start + duration)
        shape = 10 * u**3 - 15 * u**4 + 6 * u**5
        return size * shape, inside * size / duration**2 * (60 * u - 180 * u**2 + 120 * u**3)

    def motion(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x, a = np.zeros_like(t), np.zeros_like(t)
        for k in range(5):
            for start, duration, size in ((1.0 + 5.6 * k, 1.2, 0.25), (4.2 + 5.6 * k, 0.4, -0.25)):
                dx, da = stroke(t, start, duration, size)
                x, a = x + dx, a + da
        return x, a

    rng = np.random.default_rng(seed)
    times = np.sort(np.arange(0.0, 29.0, 0.125) + rng.uniform(-0.01, 0.01, 232))
    times[0] = 0.0
    position = motion(times)[0] + rng.normal(0.0, 0.004, times.size)
    grid = np.arange(0.0, float(times[-1]) + 1e-9, 0.05)
    return times, position, grid, motion(grid)[1]


def test_the_adaptive_penalty_follows_a_slam_that_one_penalty_flattens() -> None:
    """Against the analytic truth over 20 seeded tracks, the adaptive track beside its uniform twin.

    Measured (knots every 0.15 s): RMS acceleration error 1.00 against 1.47 m/s^2 (the slams reach
    9.6 m/s^2), away from the ends' half second. The bound fails if the adaptive penalty gained less
    than a tenth.
    """
    adaptive, uniform = [], []
    for seed in range(20):
        times, position, grid, truth = _slam_and_pause(seed)
        track = spline_track(times, position, np.ones_like(times), window=(0.0, float(times[-1])), zero_at=0.0)
        inside = (track.time_s > 0.5) & (track.time_s < track.time_s[-1] - 0.5)
        assert_allclose(track.time_s, grid[: track.time_s.size], atol=1e-9)
        adaptive.append((track.acceleration_mps2 - truth[: track.time_s.size])[inside])
        uniform.append((track.uniform.acceleration_mps2 - truth[: track.time_s.size])[inside])
    rms = [float(np.sqrt(np.mean(np.concatenate(errors) ** 2))) for errors in (adaptive, uniform)]
    assert rms[0] < 0.9 * rms[1]


def test_without_adaptive_rounds_the_track_is_its_own_uniform_twin() -> None:
    times, position, _, _ = _slam_and_pause(0)
    kwargs = {"window": (0.0, float(times[-1])), "zero_at": 0.0}
    plain = spline_track(times, position, np.ones_like(times), adaptive_rounds=0, **kwargs)
    adaptive = spline_track(times, position, np.ones_like(times), **kwargs)
    assert plain.uniform is None
    assert_allclose(adaptive.uniform.acceleration_mps2, plain.acceleration_mps2, rtol=0, atol=0)
    assert_allclose(adaptive.uniform.smoothed_m, plain.smoothed_m, rtol=0, atol=0)


def test_a_correction_moves_the_uniform_twin_alike() -> None:
    times, position, _, _ = _slam_and_pause(1)
    track = spline_track(times, position, np.ones_like(times), window=(0.0, float(times[-1])), zero_at=0.0)
    moved = track.corrected(lag_s=0.03, lead_s=0.05, gain=1.1)
    assert_allclose(moved.uniform.velocity_mps, track.uniform.corrected(lag_s=0.03, lead_s=0.05, gain=1.1).velocity_mps)
    assert not np.allclose(moved.uniform.velocity_mps, track.uniform.velocity_mps)


def test_the_fine_twin_is_the_same_curve_on_a_finer_grid() -> None:
    times, position, _, _ = _slam_and_pause(2)
    track = spline_track(times, position, np.ones_like(times), window=(0.0, float(times[-1])), zero_at=0.0)
    for twin in (track, track.uniform):
        fine = twin.fine
        assert np.diff(fine.time_s).max() == pytest.approx(0.01, abs=1e-9)
        at = np.searchsorted(fine.time_s, twin.time_s - 1e-9)
        # One spline read at the same instants: equal to rounding, but for the ends' shrinkage, which reads
        # its variance's median and mean on its own grid: the acceleration within 1 % of its spread.
        assert_allclose(fine.smoothed_m[at], twin.smoothed_m, rtol=0, atol=1e-12)
        assert_allclose(fine.velocity_mps[at], twin.velocity_mps, rtol=0, atol=1e-12)
        apart = np.abs(fine.acceleration_mps2[at] - twin.acceleration_mps2)
        assert apart.max() < 0.01 * np.std(twin.acceleration_mps2)
    moved = track.corrected(lag_s=0.03, gain=1.1)
    assert_allclose(moved.fine.smoothed_m, track.fine.corrected(lag_s=0.03, gain=1.1).smoothed_m, rtol=0, atol=0)


def test_a_recording_whose_first_second_was_dropped_is_zeroed_where_its_frames_are() -> None:
    # Regression: a held-out trial kept one frame at rest, lost the next 1.5 s of frames and
    # resumed mid-push. The zero was the spline's mean over the first half second, inside the gap,
    # where the third-order penalty lets the spline run on from the push: it read 0.35 m at rest.
    rng = np.random.default_rng(12)
    omega = 2 * np.pi / 2.5
    times = np.concatenate([[0.1], np.arange(1.58, 35.0, 0.125) + rng.uniform(-0.01, 0.01, 268)])
    truth = np.where(times < 1.25, 0.0, 0.15 * (1 - np.cos(omega * (times - 1.25))))
    position = 0.7 + truth + rng.normal(0, 0.004, times.size)  # the line's origin is arbitrary
    track = spline_track(times, position, np.ones_like(times), window=(0.0, 35.0), zero_at=0.1)
    at_rest = np.interp(1.25 + 2.5 * np.arange(1, 13), track.time_s, track.displacement_m)
    # The zero is the spline at the one frame of the first half second, 4 mm of noise on it and the
    # end's freedom: within 15 mm of the truth's rest, against 350 mm before.
    assert_allclose(at_rest, 0.0, atol=0.015)
