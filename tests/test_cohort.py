"""Small-cohort regressions of the benchmark, scored against the simulator's truth.

50 tests per family; the bounds sit a few points under what the methods reach (docs/methods.md
gives the full-size figures), so that a regression fails and seed-to-seed noise does not.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from estimation import run_cohort, run_trial
from estimation.cohort import estimate_cohort
from estimation.tools.ceiling import cohort_ceiling
from estimation.tools.truth import Truth, score
from synth import CohortSpec, generate_cohort


@pytest.fixture(scope="module")
def results(small_cohort: Path) -> dict[str, dict]:
    return {m: run_cohort(small_cohort, method=m) for m in ("paper", "default")}


@pytest.fixture(scope="module")
def held_out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("held_out")
    generate_cohort(folder, seed=11, spec=CohortSpec.small(), family="held_out")
    return folder


def _scores(folder: Path) -> dict[str, dict]:
    truth = Truth.read(folder)
    out = {}
    for method in ("paper", "default"):
        patients, trials = estimate_cohort(folder, method=method)
        out[method] = score(trials, truth, patients)
    return out


def test_it_scores_every_trial(results: dict[str, dict]) -> None:
    for result in results.values():
        assert result["failed"] == []
        assert result["table1"]["tests"] == 50
        assert result["table1"]["symmetry_sessions"] >= 15
        json.dumps(result, allow_nan=False)


def test_the_paper_method_lands_near_the_published_table(small_cohort: Path) -> None:
    table = _scores(small_cohort)["paper"]["table1"]
    # Published: 89.7, 85.3, 97.4, 96.5. Bands of about +-5 points: 50 synthetic tests.
    assert 84.0 < table["displacement_accuracy_pct"] < 95.0
    assert 80.0 < table["force_accuracy_pct"] < 91.0
    assert 92.0 < table["reps_accuracy_pct"] <= 100.0
    assert 90.0 < table["symmetry_accuracy_pct"] <= 100.0


@pytest.mark.parametrize("family", ["tuning", "held_out"])
def test_the_default_method_beats_the_paper_method_against_the_truth(
    family: str, small_cohort: Path, held_out: Path
) -> None:
    scores = _scores(small_cohort if family == "tuning" else held_out)
    paper, default = scores["paper"]["table1"], scores["default"]["table1"]
    for key in ("displacement_accuracy_pct", "force_accuracy_pct"):
        assert 100 - default[key] <= 0.65 * (100 - paper[key]), key
    for key in ("reps_accuracy_pct", "symmetry_accuracy_pct"):
        assert default[key] >= paper[key], key
    # The peak force is calibrated on the other patients' plates, unbiased in ratio: measured +0.7 %
    # (tuning) and -1.6 % (held out). On 50 trials the mean ratio error has a standard error of about
    # 1.3 points; the bound is over two of them.
    assert abs(scores["default"]["peak_force"]["bias_pct"]) < 3.0
    # Its 95 % interval holds the truth in 95-97 % of the 505-test cohorts' trials (`bench`). Here it is
    # fitted on four patients' plates and checked on 50 trials: measured 92 % (tuning) and 100 % (held
    # out). 85 % is about three binomial standard errors below 95; the interval of the fit's own
    # residuals' quantiles (before 2026-12-18) read 78 % on the tuning cohort, and one that lost its
    # width holds well under half.
    assert 85.0 <= scores["default"]["peak_force"]["interval_coverage_pct"] <= 100.0


def test_it_calibrates_leave_one_patient_out_and_says_so(results: dict[str, dict], small_cohort: Path) -> None:
    fit = results["default"]["machine_fit"]
    assert fit["mode"] == "leave-one-patient-out"
    assert set(fit["patients"]) == {"P01", "P02", "P03", "C01", "C02"}
    truth = json.loads((small_cohort / "ground_truth.json").read_text())["machine"]
    for params in fit["patients"].values():
        # Fitted from camera kinematics: the moving-mass fraction within 0.1 of the truth; the hips
        # ride rigidly in this family, so the track needs no gain and no delay at low frequencies
        # (the lag plus the lead). The lead that remains, with a negative lag, lifts what the
        # smoother flattened at the higher frequencies.
        assert params["moving_mass_fraction"] == pytest.approx(truth["moving_mass_fraction"], abs=0.1)
        assert params["track_gain"] == pytest.approx(1.0, abs=0.03)
        assert abs(params["track_lag_s"] + params["track_lead_s"]) < 0.02
    assert results["paper"]["machine_fit"] is None


def test_it_finds_the_hips_lag_and_gain_of_the_held_out_family(held_out: Path) -> None:
    truth = Truth.read(held_out)
    _, trials = estimate_cohort(held_out, method="default")
    fit = {t.patient: t.fitted for t in trials}
    for patient in truth.document["patients"]:
        others = [p for p in truth.document["patients"] if p["id"] != patient["id"]]
        lag = sum(p["hip_lag_s"] for p in others) / len(others)
        # At low frequencies a first-order lag is a delay of its time constant: the lag plus the
        # lead; 20 ms of slack.
        found = fit[patient["id"]]
        assert found.track_lag_s + found.track_lead_s == pytest.approx(lag, abs=0.02)
    # The hips travel 0.8-1.0 x the sled, and the tilting pelvis adds a little: the calibrated
    # track's 5-95 % range is the sled's within 5 % on average (2.6 % at seed 11).
    ratios = []
    for trial in (t for t in trials if t.result is not None):
        series = truth.series(str(trial.bundle.path.relative_to(held_out)))
        time = np.asarray(trial.result["displacement"]["time_s"], dtype=float)
        estimate = np.array([np.nan if v is None else v for v in trial.result["displacement"]["estimated_m"]])
        low, high = np.nanpercentile(estimate, [5, 95])
        true_low, true_high = np.percentile(np.interp(time, series[:, 0], series[:, 1]), [5, 95])
        ratios.append((high - low) / (true_high - true_low))
    assert np.mean(ratios) == pytest.approx(1.0, abs=0.05)


def test_it_reports_trends_for_both_series(results: dict[str, dict]) -> None:
    for key in ("reps_normalized", "peak_force_normalized"):
        for side in ("estimated", "measured"):
            block = results["default"]["trends"][key][side]
            assert block["weeks"] == [1, 2, 3, 4]
            assert all(0 < m <= 1 for m in block["mean"])


def _lost_track_trial(folder: Path) -> str:
    truth = json.loads((folder / "ground_truth.json").read_text())["trials"]
    lost = [rel for rel, t in truth.items() if t["lost_track_s"]]
    assert lost, "the generator loses one view's track in about 3 % of trials"
    return lost[0]


def test_the_smoother_does_not_interpolate_through_a_lost_track(small_cohort: Path) -> None:
    # Regression: plain GCV once chose a penalty of 3e-8 and bent the track to -8.9 m in a gap
    # (NRMSE 2.6). A view lost for seconds still costs accuracy here (0.16), not the track.
    result = run_trial(small_cohort / _lost_track_trial(small_cohort))
    assert result["accuracy"]["displacement_nrmse"] < 0.25
    assert min(v for v in result["displacement"]["estimated_m"]) > -0.25  # the gap pulls it 14 cm low


def test_one_failed_track_does_not_poison_the_machine_fit(small_cohort: Path, results: dict[str, dict]) -> None:
    # Regression: before the fit's plausibility screen, one lost track drove every other
    # patient's moving-mass fraction to 0.
    truth = json.loads((small_cohort / "ground_truth.json").read_text())["machine"]
    for params in results["default"]["machine_fit"]["patients"].values():
        assert params["moving_mass_fraction"] == pytest.approx(truth["moving_mass_fraction"], abs=0.1)


def test_the_ceiling_pairs_each_trials_band_limited_peak_with_its_own_truth(small_cohort: Path) -> None:
    # Each trial's low-passed plate force is its own truth smoothed, so its peak tracks the true
    # peak across trials (0.96 over the 505-test tuning cohort at 8 Hz). Peaks paired with another
    # trial's truth (a misordered list) correlate near 0: the bound of 0.8 catches that.
    patients, trials = estimate_cohort(small_cohort, method="paper")
    ceiling = cohort_ceiling(trials, Truth.read(small_cohort), patients)
    assert ceiling["correlation"] > 0.8
    assert ceiling["mean_abs_error_pct"] < 10.0
