"""The repeatable peak (estimation.repeatable_peak): per-repetition peaks on a known force, the calibration
curve that keeps change, and the knots that follow the frame interval."""

from __future__ import annotations

import numpy as np
from numpy.testing import assert_allclose

from estimation.change import change_agreement
from estimation.repeatable_peak import calibrate_repeatable, power_calibration, repeatable_dynamic
from estimation.repetitions import repeatable_peak_force, repetition_peaks_on, repetition_table
from estimation.smoothing import knot_spacing


def _set(peaks: list[float], *, rate: float = 100.0, period: float = 2.5) -> tuple[np.ndarray, ...]:
    """Cosine repetitions; the force of repetition k is a bump of height ``peaks[k]`` on 1,000 N at its top."""
    t = np.arange(0, len(peaks) * period, 1 / rate)
    x = 0.2 * (1 - np.cos(2 * np.pi * t / period))
    force = np.full_like(t, 1000.0)
    for k, peak in enumerate(peaks):
        top = (k + 0.5) * period
        force += (peak - 1000.0) * np.exp(-0.5 * ((t - top) / 0.1) ** 2)
    return t, x, np.gradient(x, t), force


def test_it_reads_each_repetitions_peak_and_their_interquartile_mean() -> None:
    peaks = [1500.0, 1700.0, 1600.0, 2600.0, 1550.0]
    t, x, v, force = _set(peaks)
    reps = repetition_table(t, x, v, force_n=force)
    # Each bump's top falls on a sample (0.01-s grid, tops at multiples of 1.25 s): read exactly.
    assert_allclose([r.peak_force_n for r in reps], peaks, rtol=1e-9)
    # Of five, the lowest and the highest are cut: the mean of 1,550, 1,600 and 1,700 N.
    assert_allclose(repeatable_peak_force(reps), 4850.0 / 3, rtol=1e-9)
    # So one slammed repetition does not move it, however hard the slam.
    t, x, v, force = _set([1500.0, 1700.0, 1600.0, 5000.0, 1550.0])
    slammed = repetition_table(t, x, v, force_n=force)
    assert_allclose(repeatable_peak_force(slammed), 4850.0 / 3, rtol=1e-9)


def test_it_reads_the_peak_on_a_finer_grid_than_the_table() -> None:
    peaks = [1500.0, 1700.0, 1600.0]
    t, x, v, force = _set(peaks)
    coarse = slice(None, None, 7)  # a 70-ms grid steps over the tops of 0.1-s bumps
    reps = repetition_table(t[coarse], x[coarse], v[coarse], force_n=force[coarse])
    assert max(abs(r.peak_force_n - p) for r, p in zip(reps, peaks, strict=True)) > 5.0
    assert_allclose(repetition_peaks_on(reps, t, force), peaks, rtol=1e-9)


def test_it_leaves_out_repetitions_the_machine_does_not_count() -> None:
    reps = [{"peak_force_n": 900.0, "counted": False}, {"peak_force_n": 1200.0, "counted": True}]
    assert repeatable_peak_force(reps) == 1200.0
    assert repeatable_peak_force([{"peak_force_n": None, "counted": True}]) is None


def test_its_calibration_inverts_a_known_power_law() -> None:
    plate = np.log(np.linspace(200.0, 900.0, 12))
    a, b = power_calibration(0.3 + 0.7 * plate, plate)
    assert_allclose([a, b], [0.3, 0.7], rtol=1e-12)
    assert_allclose(repeatable_dynamic(np.exp(0.3 + 0.7 * plate[4]), (a, b)), np.exp(plate[4]), rtol=1e-12)


def test_its_calibration_keeps_a_known_change_at_full_size() -> None:
    """Series whose true change is known, read by a camera that compresses the dynamic part (power 0.6)
    with noise: calibrated, the within-series change slope stays within 0.05 of 1."""
    rng = np.random.default_rng(11)
    rows, true, keys = [], [], []
    for patient in range(12):
        rest = rng.uniform(600, 900)
        level = rng.uniform(300, 700)
        for week in range(8):
            dynamic = level * np.exp(0.06 * week + rng.normal(0, 0.1))
            camera = rest + 3.0 * dynamic**0.6 * np.exp(rng.normal(0, 0.02))
            rows.append((f"P{patient}", rest, camera, rest + dynamic))
            true.append(rest + dynamic)
            keys.append(patient)
    model, interval = calibrate_repeatable(rows)
    assert_allclose(model[1], 0.6, atol=0.03)
    calibrated = [rest + repeatable_dynamic(camera - rest, model) for _, rest, camera, _ in rows]
    found = change_agreement(calibrated, true, keys)
    assert abs(found.slope - 1.0) < 0.05
    # The same camera read through a regression of the plate on it shrinks the change.
    camera = np.array([row[2] for row in rows])
    slope, offset = np.polyfit(camera, true, 1)
    assert change_agreement(offset + slope * camera, true, keys).slope < 0.95
    low, high = interval
    assert low < 0.0 < high


def test_the_knots_follow_the_frame_interval() -> None:
    for rate in (8.0, 15.0, 30.0):
        times = np.arange(0, 35, 1 / rate)
        # Knots every 1.2 frames: at 8 Hz the 0.15 s chosen there.
        assert_allclose(knot_spacing(times), 1.2 / rate, rtol=1e-9)
    # Faster than 30 Hz they stay 0.04 s apart, the spacing a 0.3-s catch needs.
    for rate in (60.0, 120.0):
        assert_allclose(knot_spacing(np.arange(0, 35, 1 / rate)), 0.04, rtol=1e-9)
    # Dropped frames in bursts do not coarsen the knots: the median interval decides.
    times = np.arange(0, 35, 1 / 30)
    kept = np.ones(times.size, bool)
    kept[100:130] = kept[400:420] = False
    assert_allclose(knot_spacing(times[kept]), 1.2 / 30, rtol=1e-9)
