"""A clinic's machine calibrated from its instrumented trials, with the evidence to adopt it or not.

:func:`calibrate_machine` runs :func:`estimation.calibrate.leave_one_patient_out` (the cohort
command's own fit) and adds what a clinic needs to decide:

- a fit for every patient who contributed trials, from everyone else's (``per_patient``), and one
  from all of them (``pooled``) for patients who contributed none, so that no trial's estimate ever
  reads its own patient's sensors;
- the jackknife standard error of each fitted parameter over the held-out patients (Efron & Stein
  1981: ``sqrt((n - 1) / n * sum (theta_i - mean theta)^2)`` over the ``n`` leave-one-out fits);
- the held-out force NRMSE of every instrumented trial under the entered machine and under its own
  patient's leave-one-out fit, by the result document's own scoring (:func:`estimation.build_result`).

The fit ``improves`` only if the mean held-out NRMSE is lower with it than with the entered machine.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .calibrate import Instrumented, leave_one_patient_out
from .io import TrialData
from .kinematics import Kinematics
from .machine import Machine
from .result import Measured, build_result

#: The fields a calibration sets on a machine profile; the profile keeps its geometry.
FITTED_FIELDS = (
    "friction_n",
    "viscous_ns_per_m",
    "moving_mass_fraction",
    "track_lag_s",
    "track_lead_s",
    "track_gain",
    "peak_model",
    "peak_interval_log",
    "rail_depth_m",
    "rail_depth_spread_m",
    "repeatable_peak_model",
    "repeatable_peak_interval_log",
)
#: The scalar fitted fields, whose spread over the leave-one-out fits is their uncertainty.
SCALAR_FIELDS = FITTED_FIELDS[:6]
#: A patient id no trial carries (codes are letters, digits and ``. _ -``).
_NOBODY = "\x00nobody"


def with_fit(machine: Machine, fitted: dict[str, Any] | Machine | None) -> Machine:
    """``machine`` with every fitted field of a calibration (a :class:`Machine` or its :func:`fitted_fields`)."""
    if fitted is None:
        return machine
    if isinstance(fitted, Machine):
        return replace(machine, **{k: getattr(fitted, k) for k in FITTED_FIELDS})
    # A fit stored before a field existed lacks it: the machine keeps its own value, the one that
    # fit was made with (``track_lead_s`` came in December 2026: no lead).
    values = {k: fitted[k] for k in FITTED_FIELDS if k in fitted}
    return replace(machine, **{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})


def fitted_fields(machine: Machine) -> dict[str, Any]:
    """A fit's fields as JSON-ready values (tuples as lists; a field the fit left unset is ``None``)."""
    return {k: list(v) if isinstance(v, tuple) else v for k in FITTED_FIELDS for v in (getattr(machine, k),)}


def instrumented(
    patient: str, data: TrialData, kinematics: Kinematics, measured: Measured | None
) -> Instrumented | None:
    """The trial's camera track beside its encoder and plate, when it has both sensors and both masses."""
    trial = data.trial
    if measured is None or measured.force_n is None or measured.displacement_m is None:
        return None
    if trial.patient_mass_kg is None or trial.weight_mass_kg is None or measured.peak_force_n is None:
        return None
    return Instrumented(
        patient,
        trial.machine,
        kinematics.track,
        measured.displacement_m,
        measured.force_n,
        measured.peak_force_n,
        trial.patient_mass_kg,
        trial.weight_mass_kg,
        trial.align_clocks,
        kinematics.rail_depth,
    )


@dataclass(frozen=True)
class CalibrationTrial:
    """One instrumented trial as the fit sees it: an id of the caller's, its patient and its estimate."""

    key: str
    patient: str
    data: TrialData
    kinematics: Kinematics
    measured: Measured


@dataclass(frozen=True)
class HeldOutForce:
    """One trial's force and peak under the entered machine and under its patient's leave-one-out fit."""

    key: str
    patient: str
    nrmse_entered: float | None
    nrmse_fitted: float | None
    peak_measured_n: float | None
    peak_entered_n: float | None
    peak_fitted_n: float | None


@dataclass(frozen=True)
class MachineFit:
    """What :func:`calibrate_machine` found."""

    per_patient: dict[str, Machine]
    pooled: Machine | None
    standard_error: dict[str, float]
    trials: list[HeldOutForce]

    def machine_for(self, patient: str) -> Machine | None:
        """The fit a trial of ``patient`` may use: without that patient's own trials."""
        return self.per_patient.get(patient, self.pooled)

    def _mean(self, field: str) -> float | None:
        values = [getattr(t, field) for t in self.trials if t.nrmse_entered is not None and t.nrmse_fitted is not None]
        return float(np.mean(values)) if values else None

    @property
    def nrmse_entered(self) -> float | None:
        return self._mean("nrmse_entered")

    @property
    def nrmse_fitted(self) -> float | None:
        return self._mean("nrmse_fitted")

    @property
    def improves(self) -> bool:
        before, after = self.nrmse_entered, self.nrmse_fitted
        return before is not None and after is not None and after < before


def _jackknife(fits: list[Machine]) -> dict[str, float]:
    if len(fits) < 2:
        return {}
    n = len(fits)
    values = np.array([[getattr(m, k) for k in SCALAR_FIELDS] for m in fits], dtype=float)
    spread = np.sqrt((n - 1) / n * np.sum((values - values.mean(axis=0)) ** 2, axis=0))
    return dict(zip(SCALAR_FIELDS, spread.tolist(), strict=True))


def _held_out(trial: CalibrationTrial, fitted: Machine | None) -> HeldOutForce:
    entered = build_result(trial.data, trial.kinematics, machine=trial.data.trial.machine, measured=trial.measured)
    after = None
    if fitted is not None:
        machine = with_fit(trial.data.trial.machine, fitted)
        after = build_result(trial.data, trial.kinematics, machine=machine, measured=trial.measured)
    return HeldOutForce(
        trial.key,
        trial.patient,
        entered["accuracy"]["force_nrmse"],
        after["accuracy"]["force_nrmse"] if after else None,
        entered["peak_force_n"]["measured"],
        entered["peak_force_n"]["estimated"],
        after["peak_force_n"]["estimated"] if after else None,
    )


def calibrate_machine(trials: list[CalibrationTrial]) -> MachineFit:
    """Fit a machine from instrumented trials, leave-one-patient-out, and score each fit on its held-out patient.

    Parameters
    ----------
    trials : list of CalibrationTrial
        The clinic's trials of one machine with encoder and force plate, already estimated
        (:func:`estimation.estimate_kinematics`, :func:`estimation.measure`). Trials without
        both masses or both sensors are left out.

    Returns
    -------
    MachineFit
    """
    usable = [(t, s) for t in trials if (s := instrumented(t.patient, t.data, t.kinematics, t.measured)) is not None]
    samples = [s for _, s in usable]
    patients = {t.patient for t, _ in usable}
    per_patient = leave_one_patient_out(samples, patients)
    # The pooled fit is the leave-one-out fit of a patient who contributed nothing.
    pooled = leave_one_patient_out(samples, {_NOBODY}).get(_NOBODY)
    held_out = [_held_out(t, per_patient.get(t.patient)) for t, _ in usable]
    return MachineFit(per_patient, pooled, _jackknife(list(per_patient.values())), held_out)
