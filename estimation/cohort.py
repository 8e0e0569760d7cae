"""A cohort folder to the paper's Table I and progress trends, by one method.

When the method's force model can be fitted (``Method.fits_machine``), the machine's friction
and moving-mass fraction are fitted leave-one-patient-out and the output says so: each
patient's trials use parameters fitted on the force plates of all *other* patients.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from .errors import InputError
from .force import FitSample, NormalEquations, machine_force, normal_equations, solve_machine
from .io import CohortBundle, TrialData, load_bundle, read_cohort
from .kinematics import Kinematics
from .machine import Machine
from .methods import get_method
from .pipeline import estimate_kinematics
from .result import Measured, build_result, measure
from .scoring import nrmse
from .summary import TrialSummary, cohort_trends, table_one

RESULT_FORMAT = "aclpress-cohort-result/1"
#: A trial whose camera force under the stored machine misses its force plate by more than
#: this NRMSE is a failed track, not information about friction: it stays out of the fit.
FIT_SCREEN_NRMSE = 0.5


@dataclass
class CohortTrial:
    """One bundle of the cohort and, once run, its result."""

    bundle: CohortBundle
    data: TrialData | None = None
    kinematics: Kinematics | None = None
    measured: Measured | None = None
    result: dict[str, Any] | None = None
    error: str | None = None
    #: The machine fitted on the other patients' force plates, when the method fits one.
    fitted: Machine | None = None

    @property
    def patient(self) -> str:
        return self.bundle.patient

    def fit_sample(self) -> FitSample | None:
        """This trial's kinematics beside its plate force, when it has both and both masses."""
        if self.kinematics is None or self.measured is None or self.measured.force_n is None:
            return None
        t = self.data.trial
        if t.patient_mass_kg is None or t.weight_mass_kg is None:
            return None
        track = self.kinematics.track
        return FitSample(
            track.acceleration_mps2, track.velocity_mps, self.measured.force_n, t.patient_mass_kg, t.weight_mass_kg
        )


def _plausible(sample: FitSample, machine: Machine) -> bool:
    predicted = machine_force(
        sample.acceleration,
        sample.velocity,
        machine=machine,
        patient_mass_kg=sample.patient_mass_kg,
        weight_mass_kg=sample.weight_mass_kg,
    )
    error = nrmse(predicted, sample.measured_force_n)
    return error is not None and error < FIT_SCREEN_NRMSE


def leave_one_patient_out(trials: list[CohortTrial]) -> dict[str, Machine]:
    """Per patient, the machine fitted on every other patient's force-plate trials."""
    per_patient: dict[str, NormalEquations] = {}
    for trial in trials:
        sample = trial.fit_sample()
        if sample is None or not _plausible(sample, trial.data.trial.machine):
            continue
        equations = normal_equations(sample, trial.data.trial.machine)
        known = per_patient.get(trial.patient)
        per_patient[trial.patient] = known + equations if known is not None else equations
    if not per_patient:
        return {}
    total = sum(per_patient.values(), NormalEquations(np.zeros((3, 3)), np.zeros(3), 0))
    reference = next(t.data.trial.machine for t in trials if t.data is not None)
    fitted = {}
    for patient in {t.patient for t in trials}:
        rest = total - per_patient[patient] if patient in per_patient else total
        if rest.samples >= 10:
            fitted[patient] = solve_machine(rest, reference)
    return fitted


def _estimate(trial: CohortTrial, method: str) -> None:
    try:
        trial.data = load_bundle(trial.bundle.path)
        trial.kinematics = estimate_kinematics(trial.data, method=method)
        trial.measured = measure(trial.kinematics, trial.data)
    except InputError as exc:
        trial.error = str(exc)


def _with_fit(machine: Machine, fitted: Machine | None) -> Machine:
    if fitted is None:
        return machine
    return replace(
        machine,
        friction_n=fitted.friction_n,
        viscous_ns_per_m=fitted.viscous_ns_per_m,
        moving_mass_fraction=fitted.moving_mass_fraction,
    )


def _fit_document(fitted: dict[str, Machine]) -> dict[str, Any] | None:
    if not fitted:
        return None
    keys = ("friction_n", "viscous_ns_per_m", "moving_mass_fraction")
    return {
        "mode": "leave-one-patient-out",
        "patients": {p: {k: getattr(m, k) for k in keys} for p, m in sorted(fitted.items())},
    }


def estimate_cohort(
    folder: Path | str, *, method: str = "default", fit_machine: bool = True
) -> tuple[list[dict[str, Any]], list[CohortTrial]]:
    """The patients of ``cohort.json`` and every trial with its result or its error (what :func:`run_cohort` sums up)."""
    chosen = get_method(method)
    patients, bundles = read_cohort(Path(folder))
    trials = [CohortTrial(b) for b in bundles]
    for trial in trials:
        _estimate(trial, chosen.name)
    fitted = leave_one_patient_out(trials) if chosen.fits_machine and fit_machine else {}
    for trial in trials:
        if trial.kinematics is not None:
            trial.fitted = fitted.get(trial.patient)
            machine = _with_fit(trial.data.trial.machine, trial.fitted)
            trial.result = build_result(trial.data, trial.kinematics, machine=machine, measured=trial.measured)
    return patients, trials


def run_cohort(folder: Path | str, *, method: str = "default", fit_machine: bool = True) -> dict[str, Any]:
    """Run every trial of a cohort folder and summarise it as the paper does.

    Parameters
    ----------
    folder : path
        A cohort folder (``docs/formats.md``).
    method : {'paper', 'default'}
    fit_machine : bool
        Where the method's force model can be fitted: fit friction and moving-mass fraction
        leave-one-patient-out.

    Returns
    -------
    dict
        The ``aclpress-cohort-result/1`` document; trials that could not be read are
        listed under ``failed`` with their error, never silently dropped.
    """
    root = Path(folder)
    patients, trials = estimate_cohort(root, method=method, fit_machine=fit_machine)
    fitted = {t.patient: t.fitted for t in trials if t.fitted is not None}
    done = [t for t in trials if t.result is not None]
    rows = [TrialSummary.from_result(t.patient, t.result) for t in done]
    involved = {p["id"]: p.get("involved_leg") for p in patients if p.get("group") == "aclr"}
    return {
        "format": RESULT_FORMAT,
        "pipeline_version": __version__,
        "method": get_method(method).name,
        "table1": table_one(rows),
        "trends": cohort_trends(rows, involved),
        "machine_fit": _fit_document(fitted),
        "trials": [_trial_entry(t, root) for t in done],
        "failed": [{"path": str(t.bundle.path.relative_to(root)), "error": t.error} for t in trials if t.error],
    }


def _trial_entry(trial: CohortTrial, root: Path) -> dict[str, Any]:
    kept = ("reps", "peak_force_n", "accuracy", "clock_offset_s")
    return {"path": str(trial.bundle.path.relative_to(root)), "patient_id": trial.patient} | {
        k: trial.result[k] for k in kept
    }
