"""A cohort folder to the paper's Table I and progress trends, by one method.

When the method's force model can be fitted (``Method.fits_machine``), the machine and camera
calibration (:mod:`estimation.calibrate`) is fitted leave-one-patient-out and the output says
so: each patient's trials use parameters fitted on the sensors of all *other* patients.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from . import __version__
from .calibrate import Instrumented, leave_one_patient_out
from .errors import InputError
from .io import CohortBundle, TrialData, load_bundle, read_cohort
from .kinematics import Kinematics
from .machine import Machine
from .machine_fit import fitted_fields, instrumented, with_fit
from .methods import get_method
from .pipeline import estimate_kinematics
from .result import Measured, build_result, measure
from .summary import TrialSummary, cohort_trends, table_one

RESULT_FORMAT = "aclpress-cohort-result/1"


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

    def instrumented(self) -> Instrumented | None:
        """This trial's track beside its encoder and plate, when it has both and both masses."""
        if self.kinematics is None:
            return None
        return instrumented(self.patient, self.data, self.kinematics, self.measured)


def _estimate(trial: CohortTrial, method: str) -> None:
    try:
        trial.data = load_bundle(trial.bundle.path)
        trial.kinematics = estimate_kinematics(trial.data, method=method)
        trial.measured = measure(trial.kinematics, trial.data)
    except InputError as exc:
        trial.error = str(exc)


def _fit_document(fitted: dict[str, Machine]) -> dict[str, Any] | None:
    if not fitted:
        return None
    return {
        "mode": "leave-one-patient-out",
        "patients": {p: fitted_fields(m) for p, m in sorted(fitted.items())},
    }


def estimate_cohort(
    folder: Path | str, *, method: str = "default", fit_machine: bool = True
) -> tuple[list[dict[str, Any]], list[CohortTrial]]:
    """The patients of ``cohort.json`` and every trial with its result or error (what :func:`run_cohort` sums up)."""
    chosen = get_method(method)
    patients, bundles = read_cohort(Path(folder))
    trials = [CohortTrial(b) for b in bundles]
    for trial in trials:
        _estimate(trial, chosen.name)
    fitted = {}
    if chosen.fits_machine and fit_machine:
        samples = [s for s in (t.instrumented() for t in trials) if s is not None]
        fitted = leave_one_patient_out(samples, {t.patient for t in trials})
    for trial in trials:
        if trial.kinematics is not None:
            trial.fitted = fitted.get(trial.patient)
            machine = with_fit(trial.data.trial.machine, trial.fitted)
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
