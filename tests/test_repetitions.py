"""Repetition counting (the machine's rule, with and without hysteresis), percent symmetry (eq. 4), the table."""

from __future__ import annotations

import numpy as np
import pytest

from estimation.repetitions import count_repetitions, percent_symmetry, repetition_table


def _cycles(count: int, *, rate: float = 20.0, period: float = 2.5) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(0, count * period, 1 / rate)
    return t, 0.2 * (1 - np.cos(2 * np.pi * t / period))


@pytest.mark.parametrize("count", [1, 5, 14])
def test_it_counts_one_negative_crossing_per_cycle(count: int) -> None:
    _, x = _cycles(count)
    assert count_repetitions(x) == count
    assert count_repetitions(x, hysteresis_m=0.01) == count


def test_it_counts_nothing_in_a_constant_signal() -> None:
    assert count_repetitions(np.full(100, 0.3)) == 0
    assert count_repetitions(np.full(100, 0.3), hysteresis_m=0.01) == 0


def test_a_hysteresis_band_ignores_wobble_that_the_plain_rule_counts() -> None:
    t, x = _cycles(10)
    wobble = x.copy()
    # A 1-cm wobble at the mean on every return: the plain rule counts each crossing of it.
    for k in range(10):
        near = (t > k * 2.5 + 1.85) & (t < k * 2.5 + 2.0)
        wobble[near] = 0.2 + 0.01 * np.sin(40 * t[near])
    assert count_repetitions(wobble) > 10
    assert count_repetitions(wobble, hysteresis_m=0.02) == 10


def test_a_failed_push_below_the_mean_is_listed_but_not_counted() -> None:
    t, x = _cycles(6)
    last = t > 5 * 2.5
    x[last] *= 0.4  # the sixth push reaches 40 % of the range: below the set's mean
    assert count_repetitions(x) == 5
    reps = repetition_table(t, x, np.gradient(x, t))
    assert len(reps) == 6
    assert [r.counted for r in reps] == [True] * 5 + [False]
    assert "incomplete" in reps[5].flags and all("incomplete" not in r.flags for r in reps[:5])


def test_a_failed_push_above_the_mean_is_counted_as_the_machine_counts_it() -> None:
    t, x = _cycles(6)
    x[t > 5 * 2.5] *= 0.8  # 80 % of the range: above the set's mean, so the machine counts it
    assert count_repetitions(x) == 6
    reps = repetition_table(t, x, np.gradient(x, t))
    assert all(r.counted for r in reps) and "incomplete" in reps[5].flags  # short, but counted


def test_it_computes_percent_symmetry_as_equation_4() -> None:
    assert percent_symmetry(12, 15) == pytest.approx(80.0, rel=1e-12)
    assert percent_symmetry(15, 12) == pytest.approx(80.0, rel=1e-12)
    assert percent_symmetry(0, 0) is None
    assert percent_symmetry(None, 3) is None


def test_it_tabulates_each_repetition_and_flags_control_problems() -> None:
    t = np.arange(0, 30, 0.05)
    x = np.zeros_like(t)
    starts = [1.0, 4.0, 7.0, 13.0, 16.0]  # a 3.5-s break before the 4th repetition
    ranges = [0.40, 0.40, 0.40, 0.40, 0.25]  # the last is incomplete
    returns = [1.2, 1.2, 1.2, 1.2, 0.35]  # and slammed (return speed 2.1 times the others)
    for start, extent, back in zip(starts, ranges, returns, strict=False):
        up = (t >= start) & (t < start + 1.0)
        x[up] = extent * (1 - np.cos(np.pi * (t[up] - start))) / 2
        down = (t >= start + 1.0) & (t < start + 1.0 + back)
        x[down] = extent * (1 + np.cos(np.pi * (t[down] - start - 1.0) / back)) / 2
    v = np.gradient(x, t)
    reps = repetition_table(t, x, v, force_n=np.full_like(t, 900.0))
    assert len(reps) == 5
    assert reps[0].range_m == pytest.approx(0.40, abs=0.005)  # grid sampling of the peak
    assert reps[0].peak_velocity_mps == pytest.approx(0.40 * np.pi / 2, rel=0.02)
    assert reps[2].flags == ["break"]
    assert "incomplete" in reps[4].flags and "slam" in reps[4].flags
    assert all(not r.flags for r in reps[:2])
    assert reps[0].mean_power_w > 0
