"""The machine calibration a clinic fits from its instrumented trials (``estimation.calibrate_machine``)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from estimation import CalibrationTrial, Machine, calibrate_machine, estimate_kinematics, fitted_fields, with_fit
from estimation.cohort import estimate_cohort
from estimation.io import load_bundle, read_cohort
from estimation.machine_fit import _jackknife
from estimation.result import build_result, measure


@pytest.fixture(scope="module")
def instrumented_trials(small_cohort: Path) -> list[CalibrationTrial]:
    _, bundles = read_cohort(small_cohort)
    trials = []
    for bundle in bundles:
        data = load_bundle(bundle.path)
        kinematics = estimate_kinematics(data, method="default")
        trials.append(CalibrationTrial(str(bundle.path), bundle.patient, data, kinematics, measure(kinematics, data)))
    return trials


@pytest.fixture(scope="module")
def fit(instrumented_trials):
    return calibrate_machine(instrumented_trials)


def test_it_fits_each_patient_exactly_as_the_cohort_command_does(fit, small_cohort: Path) -> None:
    _, trials = estimate_cohort(small_cohort)
    cohort = {t.patient: t.fitted for t in trials}
    assert set(fit.per_patient) == set(cohort)
    for patient, machine in fit.per_patient.items():
        assert fitted_fields(machine) == fitted_fields(cohort[patient])  # the same code on the same data


def test_a_patients_own_sensors_never_enter_their_fit(instrumented_trials, fit) -> None:
    """Scramble P01's encoder and plate: P01's fit is bit for bit the same; the others' are not."""

    def scrambled(trial: CalibrationTrial) -> CalibrationTrial:
        m = trial.measured
        nonsense = replace(m, displacement_m=m.displacement_m[::-1], force_n=3.0 * m.force_n[::-1], peak_force_n=1.0)
        return replace(trial, measured=nonsense)

    again = calibrate_machine([scrambled(t) if t.patient == "P01" else t for t in instrumented_trials])
    assert fitted_fields(again.per_patient["P01"]) == fitted_fields(fit.per_patient["P01"])
    assert fitted_fields(again.per_patient["P02"]) != fitted_fields(fit.per_patient["P02"])
    assert fitted_fields(again.pooled) != fitted_fields(fit.pooled)  # the pooled fit reads every patient


def test_a_patient_without_instrumented_trials_gets_the_pooled_fit(fit) -> None:
    assert fit.machine_for("P99") is fit.pooled and fit.pooled is not None
    assert fit.machine_for("P01") is fit.per_patient["P01"]


def test_it_scores_the_fit_on_held_out_patients_and_improves_the_force(fit) -> None:
    # Each trial of the small cohort (50, all instrumented) is scored under its own patient's fit.
    assert len(fit.trials) == 50 and all(t.nrmse_fitted is not None for t in fit.trials)
    # The entered profile has no friction and the full moving mass; the simulator's machine has
    # both: the fit must lower the held-out force error (docs/methods.md gives the figures).
    assert fit.nrmse_fitted < fit.nrmse_entered and fit.improves


def test_the_standard_error_is_the_jackknife_over_patients() -> None:
    """Three leave-one-out fits with friction 10, 20, 30 N: sqrt(2/3 x 200) = 11.547 N."""
    fits = [Machine(friction_n=f, track_gain=1.0) for f in (10.0, 20.0, 30.0)]
    spread = _jackknife(fits)
    assert spread["friction_n"] == pytest.approx(np.sqrt(2.0 / 3.0 * 200.0), rel=1e-12)
    assert spread["track_gain"] == 0.0
    assert _jackknife(fits[:1]) == {}  # one fit has no spread to measure


def test_a_stored_fit_applies_as_the_fitted_machine_does(fit) -> None:
    machine = fit.per_patient["P01"]
    entered = Machine(name="entered", friction_n=0.0)
    assert with_fit(entered, fitted_fields(machine)) == with_fit(entered, machine)  # JSON round trip
    assert with_fit(entered, None) is entered


def test_a_fit_stored_before_the_track_lead_existed_applies_without_one(fit) -> None:
    stored = fitted_fields(fit.per_patient["P01"])
    del stored["track_lead_s"]
    applied = with_fit(Machine(name="entered"), stored)
    assert applied.track_lead_s == 0.0
    assert applied.track_lag_s == stored["track_lag_s"]


def test_a_fit_stored_with_five_peak_coefficients_applies_to_the_first_five_features(small_cohort: Path, fit) -> None:
    """A fit from before the uniform track's peaks joined the model: the same as seven with two zeros."""
    _, bundles = read_cohort(small_cohort)
    data = load_bundle(bundles[0].path)
    kinematics = estimate_kinematics(data, method="default")
    fitted = fit.per_patient[bundles[0].patient]
    five = replace(fitted, peak_model=fitted.peak_model[:5])
    padded = replace(fitted, peak_model=(*fitted.peak_model[:5], 0.0, 0.0))
    peaks = [build_result(data, kinematics, machine=m)["peak_force_n"]["estimated"] for m in (five, padded)]
    assert len(fitted.peak_model) == 7
    assert peaks[0] == pytest.approx(peaks[1], rel=1e-12)
