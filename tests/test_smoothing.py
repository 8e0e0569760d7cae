"""The P-spline track's acceleration near the ends of a recording (`estimation/smoothing.py`)."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from estimation import smoothing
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
    mid-repetition, where the true acceleration is not zero.
    """
    omega = 2 * np.pi / 2.5
    edges, middles = [], []
    for seed in range(seeds):
        rng = np.random.default_rng(seed)
        times = np.sort(np.arange(0.0, 20.3, 0.125) + rng.uniform(-0.01, 0.01, 163))
        times[0] = 0.0
        position = 0.15 * (1 - np.cos(omega * times)) + rng.normal(0.0, 0.004, times.size)
        track = spline_track(times, position, np.ones_like(times), window=(0.0, float(times[-1])), zero_at=0.0)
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

    Measured: the ends' RMS error 0.92 m/s^2 with it against 1.44 without (the true acceleration
    there reaches 0.95); the middle 0.0286 against 0.0287. The bounds leave room for BLAS rounding
    and would fail if the shrinkage stopped acting at the ends (ratio 1) or reached the middle.
    """
    shrunk_edge, shrunk_middle = _acceleration_errors(40)
    monkeypatch.setattr(smoothing, "_edge_shrinkage", lambda acceleration, variance: acceleration)
    plain_edge, plain_middle = _acceleration_errors(40)
    assert shrunk_edge < 0.8 * plain_edge
    assert shrunk_middle == pytest.approx(plain_middle, rel=0.02)
