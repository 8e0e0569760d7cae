"""A cohort folder to the paper's Table I and progress trends, by either method.

For the ``default`` method the machine's friction and moving-mass fraction are fitted
leave-one-patient-out, and the output says so: each patient's trials use parameters
fitted on the force plates of all *other* patients.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from .bundle import TrialData, load_bundle
from .errors import InputError
from .force import FitSample, NormalEquations, machine_force, normal_equations, solve_machine
from .machine import Machine
from .pipeline import METHODS, Kinematics, Measured, build_result, estimate_kinematics, measure
from .repetitions import percent_symmetry
from .scoring import nrmse
from .trends import trend_document

COHORT_FORMAT = "aclpress-cohort/1"
RESULT_FORMAT = "aclpress-cohort-result/1"
TREND_LOAD = 0.5


@dataclass
class CohortTrial:
    """One bundle of the cohort and, once run, its result."""

    path: Path
    patient: str
    data: TrialData | None = None
    kinematics: Kinematics | None = None
    measured: Measured | None = None
    result: dict[str, Any] | None = None
    error: str | None = None


def read_cohort(folder: Path) -> tuple[list[dict[str, Any]], list[CohortTrial]]:
    """Validate ``cohort.json`` and list each patient's trial bundles (folders or zips)."""
    folder = Path(folder)
    try:
        doc = json.loads((folder / "cohort.json").read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError("is missing from the cohort folder", file="cohort.json") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"is not valid JSON ({exc})", file="cohort.json") from exc
    if not isinstance(doc, dict) or doc.get("format") != COHORT_FORMAT:
        raise InputError(f"must be {COHORT_FORMAT!r}", file="cohort.json", field="format")
    patients = doc.get("patients")
    if not isinstance(patients, list) or not patients:
        raise InputError("must be a non-empty list", file="cohort.json", field="patients")
    trials = []
    seen = set()
    for k, patient in enumerate(patients):
        where = f"patients[{k}]"
        if not isinstance(patient, dict) or not isinstance(patient.get("id"), str) or not patient["id"]:
            raise InputError("needs a string id", file="cohort.json", field=where)
        if patient["id"] in seen:
            raise InputError(f"id {patient['id']!r} appears twice", file="cohort.json", field=where)
        seen.add(patient["id"])
        if patient.get("group") not in ("aclr", "control"):
            raise InputError("group must be 'aclr' or 'control'", file="cohort.json", field=f"{where}.group")
        if patient.get("involved_leg") not in ("left", "right", None):
            raise InputError("must be 'left', 'right' or null", file="cohort.json", field=f"{where}.involved_leg")
        base = folder / patient["id"]
        if not base.is_dir():
            continue
        bundles = sorted({p.parent for p in base.rglob("trial.json")} | set(base.rglob("*.zip")))
        trials += [CohortTrial(path=b, patient=patient["id"]) for b in bundles]
    return patients, trials


#: A trial whose camera force under the stored machine misses its force plate by more than
#: this NRMSE is a failed track, not information about friction: it stays out of the fit.
FIT_SCREEN_NRMSE = 0.5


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


def _leave_one_patient_out(trials: list[CohortTrial]) -> dict[str, Machine]:
    """Per patient, the machine fitted on every other patient's force-plate trials."""
    per_patient: dict[str, NormalEquations] = {}
    for trial in trials:
        if trial.kinematics is None or trial.data.force_plate is None:
            continue
        measured = trial.measured
        t = trial.data.trial
        if measured is None or measured.force_n is None or t.patient_mass_kg is None or t.weight_mass_kg is None:
            continue
        sample = FitSample(
            trial.kinematics.track.acceleration_mps2,
            trial.kinematics.track.velocity_mps,
            measured.force_n,
            t.patient_mass_kg,
            t.weight_mass_kg,
        )
        if not _plausible(sample, t.machine):
            continue
        equations = normal_equations(sample, t.machine)
        per_patient[trial.patient] = (
            per_patient[trial.patient] + equations if trial.patient in per_patient else equations
        )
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


def _mean_accuracy(errors: list[float | None]) -> float | None:
    values = [e for e in errors if e is not None and math.isfinite(e)]
    return float(np.mean([100.0 * (1.0 - e) for e in values])) if values else None


def table_one(trials: list[CohortTrial]) -> dict[str, Any]:
    """The paper's Table I from per-trial result documents."""
    scored = [t.result for t in trials if t.result is not None and t.result["reps"]["measured"] is not None]
    sessions: dict[tuple[str, Any, Any], dict[str, dict[str, Any]]] = defaultdict(dict)
    for t in trials:
        if t.result is not None and t.result["reps"]["measured"] is not None:
            info = t.result["trial"]
            sessions[(t.patient, info["week"], info["load_fraction_bw"])][info["leg"]] = t.result["reps"]
    symmetry_errors = []
    for legs in sessions.values():
        if "left" in legs and "right" in legs:
            est = percent_symmetry(legs["right"]["estimated"], legs["left"]["estimated"])
            meas = percent_symmetry(legs["right"]["measured"], legs["left"]["measured"])
            if est is not None and meas:
                symmetry_errors.append(abs(est - meas) / meas)
    return {
        "tests": len(scored),
        "displacement_accuracy_pct": _mean_accuracy([r["accuracy"]["displacement_nrmse"] for r in scored]),
        "force_accuracy_pct": _mean_accuracy([r["accuracy"]["force_nrmse"] for r in scored]),
        "reps_accuracy_pct": _mean_accuracy([r["accuracy"]["reps_error"] for r in scored]),
        "symmetry_accuracy_pct": _mean_accuracy(symmetry_errors),
        "symmetry_sessions": len(symmetry_errors),
    }


def cohort_trends(patients: list[dict[str, Any]], trials: list[CohortTrial]) -> dict[str, Any]:
    """Normalised repetitions and peak force of the involved leg at 50 % body weight, per week."""
    involved = {p["id"]: p.get("involved_leg") for p in patients if p.get("group") == "aclr"}
    records: dict[str, dict[str, list[tuple[str, int, float]]]] = {
        "reps_normalized": {"estimated": [], "measured": []},
        "peak_force_normalized": {"estimated": [], "measured": []},
    }
    for t in trials:
        if t.result is None:
            continue
        info = t.result["trial"]
        if involved.get(t.patient) != info["leg"] or info["week"] is None:
            continue
        if info["load_fraction_bw"] is None or abs(info["load_fraction_bw"] - TREND_LOAD) > 1e-6:
            continue
        for key, block in (("reps_normalized", "reps"), ("peak_force_normalized", "peak_force_n")):
            for side in ("estimated", "measured"):
                value = t.result[block][side]
                if value is not None:
                    records[key][side].append((t.patient, int(info["week"]), float(value)))
    return {key: {side: trend_document(rows) for side, rows in sides.items()} for key, sides in records.items()}


def run_cohort(folder: Path | str, *, method: str = "default", fit_machine: bool = True) -> dict[str, Any]:
    """Run every trial of a cohort folder and summarise it as the paper does.

    Parameters
    ----------
    folder : path
        A cohort folder (``docs/formats.md``).
    method : {'paper', 'default'}
    fit_machine : bool
        For ``default``: fit friction and moving-mass fraction leave-one-patient-out.

    Returns
    -------
    dict
        The ``aclpress-cohort-result/1`` document; trials that could not be read are
        listed under ``failed`` with their error, never silently dropped.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    patients, trials = read_cohort(Path(folder))
    for trial in trials:
        try:
            trial.data = load_bundle(trial.path)
        except InputError as exc:
            trial.error = str(exc)
    for trial in trials:
        if trial.data is None:
            continue
        try:
            trial.kinematics = estimate_kinematics(trial.data, method=method)
            trial.measured = measure(trial.kinematics, trial.data)
        except InputError as exc:
            trial.error = str(exc)
    fitted = _leave_one_patient_out(trials) if method == "default" and fit_machine else {}
    for trial in trials:
        if trial.kinematics is not None:
            machine = trial.data.trial.machine
            if trial.patient in fitted:
                f = fitted[trial.patient]
                machine = replace(
                    machine,
                    friction_n=f.friction_n,
                    viscous_ns_per_m=f.viscous_ns_per_m,
                    moving_mass_fraction=f.moving_mass_fraction,
                )
            trial.result = build_result(trial.data, trial.kinematics, machine=machine, measured=trial.measured)
    root = Path(folder)
    return {
        "format": RESULT_FORMAT,
        "pipeline_version": __version__,
        "method": method,
        "table1": table_one(trials),
        "trends": cohort_trends(patients, trials),
        "machine_fit": {
            "mode": "leave-one-patient-out",
            "patients": {
                p: {
                    "friction_n": m.friction_n,
                    "viscous_ns_per_m": m.viscous_ns_per_m,
                    "moving_mass_fraction": m.moving_mass_fraction,
                }
                for p, m in sorted(fitted.items())
            },
        }
        if fitted
        else None,
        "trials": [
            {
                "path": str(t.path.relative_to(root)),
                "patient_id": t.patient,
                "reps": t.result["reps"] if t.result else None,
                "peak_force_n": t.result["peak_force_n"] if t.result else None,
                "accuracy": t.result["accuracy"] if t.result else None,
                "clock_offset_s": t.result["clock_offset_s"] if t.result else None,
            }
            for t in trials
            if t.result is not None
        ],
        "failed": [{"path": str(t.path.relative_to(root)), "error": t.error} for t in trials if t.error],
    }
