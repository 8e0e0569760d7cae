"""Small-cohort regression of the benchmark: the paper method near the paper, the default far better."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from estimation import run_cohort, run_trial
from synth import CohortSpec, generate_cohort


@pytest.fixture(scope="module")
def results(small_cohort: Path) -> dict[str, dict]:
    return {m: run_cohort(small_cohort, method=m) for m in ("paper", "default")}


def test_it_scores_every_trial(results: dict[str, dict]) -> None:
    for result in results.values():
        assert result["failed"] == []
        assert result["table1"]["tests"] == 50
        assert result["table1"]["symmetry_sessions"] >= 15
        json.dumps(result, allow_nan=False)


def test_the_paper_method_lands_near_the_published_table(results: dict[str, dict]) -> None:
    table = results["paper"]["table1"]
    # Published: 89.7, 85.3, 97.4, 96.5. Bands of about +-5 points: 50 synthetic tests.
    assert 84.0 < table["displacement_accuracy_pct"] < 95.0
    assert 80.0 < table["force_accuracy_pct"] < 91.0
    assert 92.0 < table["reps_accuracy_pct"] <= 100.0
    assert 90.0 < table["symmetry_accuracy_pct"] <= 100.0


def test_the_default_method_halves_the_paper_methods_error(results: dict[str, dict]) -> None:
    paper, default = results["paper"]["table1"], results["default"]["table1"]
    for key in ("displacement_accuracy_pct", "force_accuracy_pct"):
        assert 100 - default[key] <= 0.6 * (100 - paper[key]), key
    assert default["displacement_accuracy_pct"] > 95.0
    assert default["force_accuracy_pct"] > 91.5
    assert default["reps_accuracy_pct"] >= 98.5
    assert default["symmetry_accuracy_pct"] >= 98.0


def test_it_fits_the_machine_leave_one_patient_out_and_says_so(results: dict[str, dict], small_cohort: Path) -> None:
    fit = results["default"]["machine_fit"]
    assert fit["mode"] == "leave-one-patient-out"
    assert set(fit["patients"]) == {"P01", "P02", "P03", "C01", "C02"}
    truth = json.loads((small_cohort / "ground_truth.json").read_text())["machine"]
    for params in fit["patients"].values():
        # Fitted from camera kinematics: the moving-mass fraction within 0.1 of the truth.
        assert params["moving_mass_fraction"] == pytest.approx(truth["moving_mass_fraction"], abs=0.1)
    assert results["paper"]["machine_fit"] is None


def test_it_reports_trends_for_both_series(results: dict[str, dict]) -> None:
    for key in ("reps_normalized", "peak_force_normalized"):
        for side in ("estimated", "measured"):
            block = results["default"]["trends"][key][side]
            assert block["weeks"] == [1, 2, 3, 4]
            assert all(0 < m <= 1 for m in block["mean"])


@pytest.fixture(scope="module")
def seed7(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The demo's cohort: its P02/week01/left_50 loses the track of one view for 2.8 s."""
    folder = tmp_path_factory.mktemp("seed7")
    generate_cohort(folder, seed=7, spec=CohortSpec.small())
    return folder


def test_the_smoother_does_not_interpolate_through_a_lost_track(seed7: Path) -> None:
    # Plain GCV chose a penalty of 3e-8 here and bent the track to -8.9 m in the gap (NRMSE 2.6).
    result = run_trial(seed7 / "P02" / "week01" / "left_50")
    assert result["accuracy"]["displacement_nrmse"] < 0.1
    assert min(v for v in result["displacement"]["estimated_m"]) > -0.1


def test_one_failed_track_does_not_poison_the_machine_fit(seed7: Path) -> None:
    # Before the fit's plausibility screen, the trial above drove every other patient's
    # moving-mass fraction to 0.
    truth = json.loads((seed7 / "ground_truth.json").read_text())["machine"]
    fit = run_cohort(seed7, method="default")["machine_fit"]["patients"]
    for params in fit.values():
        assert params["moving_mass_fraction"] == pytest.approx(truth["moving_mass_fraction"], abs=0.1)
