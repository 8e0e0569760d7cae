"""Scoring an estimate against a sensor: the NRMSE's range is the sensor's own, in the window."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
from numpy.testing import assert_allclose

from estimation import run_trial
from estimation.io import load_bundle
from estimation.kinematics import trial_window
from estimation.scoring import nrmse, sample_at, sensor_range


def _spiky_plate() -> tuple[np.ndarray, np.ndarray]:
    """A 1-kHz plate at 500 N with one 20-ms spike to 900 N centred between the 0.1-s grid's points."""
    t = np.arange(0.0, 10.0, 0.001)
    return t, 500.0 + 400.0 * np.clip(1.0 - np.abs(t - 5.05) / 0.01, 0.0, None)


def test_it_divides_by_the_sensors_own_range_whatever_the_grid() -> None:
    t, force = _spiky_plate()
    spread = sensor_range(t, force, (0.0, 10.0))
    assert spread == 400.0
    for step in (0.1, 0.05, 0.02):
        grid = np.arange(0.0, 9.95, step)
        measured = sample_at(t, force, grid)
        # A constant 20-N error is 20 / 400 of the plate's range on every grid, exactly (float rounding only).
        assert_allclose(nrmse(measured + 20.0, measured, spread=spread), 0.05, rtol=1e-12)


def test_regression_the_range_read_at_the_estimates_times_shrank_with_a_coarser_grid() -> None:
    # The bug this pins: the range was read off the plate resampled at the estimate's times, which
    # misses a spike between them, so the same error read worse for a method with a coarser grid.
    t, force = _spiky_plate()
    grid = np.arange(0.0, 9.95, 0.1)
    measured = sample_at(t, force, grid)
    assert np.ptp(measured) == 0.0
    assert nrmse(measured + 20.0, measured) is None
    assert nrmse(measured + 20.0, measured, spread=sensor_range(t, force, (0.0, 10.0))) == 0.05


def test_it_reads_the_range_inside_the_window_on_the_sensors_clock() -> None:
    t, force = _spiky_plate()
    assert sensor_range(t, force, (0.0, 5.0)) == 0.0
    # The spike at sensor time 5.05 s is camera time 4.05 s when the sensor's clock runs 1 s ahead.
    assert sensor_range(t, force, (4.0, 4.5), offset_s=1.0) == 400.0
    assert sensor_range(t, force, (20.0, 30.0)) is None


def test_a_result_divides_its_errors_by_the_sensors_own_ranges(trial_bundle: Path) -> None:
    result = run_trial(trial_bundle)
    data = load_bundle(trial_bundle)
    start, end = trial_window(data)
    offset = result["clock_offset_s"]
    fp_t, fp_f = data.force_plate
    inside = (fp_t >= start + offset) & (fp_t <= end + offset)
    accuracy = result["accuracy"]
    # The same two numbers divided: equal to float rounding.
    assert_allclose(accuracy["force_nrmse"], accuracy["force_rmse_n"] / np.ptp(fp_f[inside]), rtol=1e-12)
    assert accuracy["force_nrmse"] > 0.0


def test_regression_the_plates_peak_was_read_over_the_estimates_grid(small_cohort: Path, tmp_path: Path) -> None:
    # It was read over the estimate's grid, which for `paper` (the camera's mean rate) ends up to a
    # frame before the window does: a plate's peak in that last stretch was the `paper` result's to miss.
    truth = json.loads((small_cohort / "ground_truth.json").read_text())["trials"]
    for rel in (rel for rel, t in truth.items() if t["clock_offset_s"] == 0.0):
        end = trial_window(load_bundle(small_cohort / rel))[1]
        grid_end = run_trial(small_cohort / rel, method="paper")["force"]["time_s"][-1]
        if end - grid_end > 0.02:  # four plate samples at 192 Hz
            break
    assert end - grid_end > 0.02, "no trial of the cohort has a `paper` grid that ends short of its window"
    bundle = shutil.copytree(small_cohort / rel, tmp_path / "t")
    plate = np.loadtxt(bundle / "force_plate.csv", delimiter=",", skiprows=1)
    plate[(plate[:, 0] > grid_end) & (plate[:, 0] <= end), 1] = 5000.0  # above any push
    np.savetxt(bundle / "force_plate.csv", plate, delimiter=",", header="time_s,force_n", comments="", fmt="%.4f")
    for method in ("paper", "default"):
        assert run_trial(bundle, method=method)["peak_force_n"]["measured"] == 5000.0
