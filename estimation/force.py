"""Foot-plate force from the sled's acceleration: the leg press's dynamic model.

:func:`paper_force` is eq. 3 of the reference paper (Kim et al. 2018):

.. math::
    f = \\frac{1}{\\cos(\\alpha+\\beta)}\\Big(\\big(m + m_s + \\tfrac{I}{r_1^2}\\big)\\ddot x
        + \\tfrac{r_2}{r_1} m_w g + (m + m_s) g \\sin\\beta\\Big)

:func:`machine_force` completes it. Eq. 2 treats the weight stack as a static load,
but the stack moves ``r_2 / r_1`` times the sled's travel, so its tension is
``m_w (g + (r_2/r_1) \\ddot x)`` and it adds ``m_w (r_2/r_1)^2`` of effective mass; the
sled also meets Coulomb and viscous friction, and only a fraction ``phi`` of the
patient's mass rides with the sled (the legs pivot on the fixed feet):

.. math::
    f \\cos(\\alpha+\\beta) = \\big(\\phi m + m_s + \\tfrac{I}{r_1^2} + m_w \\tfrac{r_2^2}{r_1^2}\\big)\\ddot x
        + \\tfrac{r_2}{r_1} m_w g + (\\phi m + m_s) g \\sin\\beta
        + F_c \\tanh(\\dot x / v_0) + c\\,\\dot x

:func:`fit_machine` estimates ``phi, F_c, c`` by bounded linear least squares from trials
that have a force plate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy.linalg import cholesky, solve_triangular
from scipy.optimize import lsq_linear

from .machine import Machine

G = 9.80665
#: Velocity scale of the smoothed Coulomb friction sign (m/s).
FRICTION_VELOCITY_MPS = 0.05


def paper_force(
    acceleration: np.ndarray, *, machine: Machine, patient_mass_kg: float, weight_mass_kg: float
) -> np.ndarray:
    """Eq. 3 of the reference paper, on the sled acceleration (m/s^2); newtons."""
    m, ms, mw = patient_mass_kg, machine.sled_mass_kg, weight_mass_kg
    inertia = m + ms + machine.pulley_inertia_kgm2 / machine.r1_m**2
    static = machine.r2_m / machine.r1_m * mw * G + (m + ms) * G * math.sin(machine.beta)
    return (inertia * np.asarray(acceleration) + static) / math.cos(machine.alpha + machine.beta)


def _known_terms(acceleration: np.ndarray, machine: Machine, weight_mass_kg: float) -> np.ndarray:
    """Every term of the complete model that does not depend on fitted parameters."""
    ratio = machine.r2_m / machine.r1_m
    inertia = machine.sled_mass_kg + machine.pulley_inertia_kgm2 / machine.r1_m**2 + weight_mass_kg * ratio**2
    return inertia * acceleration + ratio * weight_mass_kg * G + machine.sled_mass_kg * G * math.sin(machine.beta)


def _regressors(acceleration: np.ndarray, velocity: np.ndarray, machine: Machine, patient_mass_kg: float) -> np.ndarray:
    """Columns multiplying ``phi``, ``F_c`` and ``c`` in the complete model."""
    return np.column_stack(
        [
            patient_mass_kg * (acceleration + G * math.sin(machine.beta)),
            np.tanh(velocity / FRICTION_VELOCITY_MPS),
            velocity,
        ]
    )


def machine_force(
    acceleration: np.ndarray,
    velocity: np.ndarray,
    *,
    machine: Machine,
    patient_mass_kg: float,
    weight_mass_kg: float,
) -> np.ndarray:
    """The complete model (module docstring), with the machine's fitted friction and mass fraction; newtons."""
    acceleration, velocity = np.asarray(acceleration), np.asarray(velocity)
    params = np.array([machine.moving_mass_fraction, machine.friction_n, machine.viscous_ns_per_m])
    along_rail = (
        _known_terms(acceleration, machine, weight_mass_kg)
        + _regressors(acceleration, velocity, machine, patient_mass_kg) @ params
    )
    return along_rail / math.cos(machine.alpha + machine.beta)


@dataclass(frozen=True)
class FitSample:
    """One trial's kinematics and measured force on a common grid, for :func:`fit_machine`."""

    acceleration: np.ndarray
    velocity: np.ndarray
    measured_force_n: np.ndarray
    patient_mass_kg: float
    weight_mass_kg: float


@dataclass(frozen=True)
class NormalEquations:
    """Sums of a least-squares problem; adding and subtracting them makes leave-one-out cheap."""

    gram: np.ndarray
    moment: np.ndarray
    samples: int

    def __add__(self, other: NormalEquations) -> NormalEquations:
        return NormalEquations(self.gram + other.gram, self.moment + other.moment, self.samples + other.samples)

    def __sub__(self, other: NormalEquations) -> NormalEquations:
        return NormalEquations(self.gram - other.gram, self.moment - other.moment, self.samples - other.samples)


def normal_equations(sample: FitSample, machine: Machine) -> NormalEquations:
    """The fit's normal equations contributed by one trial (finite samples only)."""
    ok = np.isfinite(sample.measured_force_n) & np.isfinite(sample.acceleration) & np.isfinite(sample.velocity)
    a, v = sample.acceleration[ok], sample.velocity[ok]
    target = sample.measured_force_n[ok] * math.cos(machine.alpha + machine.beta) - _known_terms(
        a, machine, sample.weight_mass_kg
    )
    x = _regressors(a, v, machine, sample.patient_mass_kg)
    return NormalEquations(x.T @ x, x.T @ target, int(ok.sum()))


#: Bounds of the fitted ``(phi, F_c, c)``: a share of the body between none and 1.5 times it
#: (the feet-fixed legs can add inertia), and friction that resists motion.
FIT_BOUNDS = (np.array([0.0, 0.0, 0.0]), np.array([1.5, np.inf, np.inf]))


def solve_machine(equations: NormalEquations, machine: Machine, *, ridge: float = 1e-9) -> Machine:
    """Machine with ``moving_mass_fraction``, ``friction_n``, ``viscous_ns_per_m`` from summed normal equations.

    The bounded least-squares problem is solved by ``scipy.optimize.lsq_linear`` on the
    equivalent square system ``R x = R^-T X^T y`` (``R`` the Cholesky factor of the Gram
    matrix), so a parameter at its bound leaves the others at their constrained optimum.
    A small ridge, relative to each regressor's own scale, keeps the solve defined when a
    regressor does not vary (e.g. a single trial at constant speed).
    """
    if equations.samples < 10:
        raise ValueError(f"fitting a machine needs force-plate samples from trials; got {equations.samples}")
    gram = equations.gram + ridge * np.diag(np.diag(equations.gram))
    upper = cholesky(gram)
    target = solve_triangular(upper, equations.moment, trans="T")
    phi, friction, viscous = lsq_linear(upper, target, bounds=FIT_BOUNDS).x
    return replace(
        machine, moving_mass_fraction=float(phi), friction_n=float(friction), viscous_ns_per_m=float(viscous)
    )


def fit_machine(samples: list[FitSample], machine: Machine) -> Machine:
    """Fit a machine's friction and moving-mass fraction from trials with a force plate.

    Parameters
    ----------
    samples : list of FitSample
        Camera-estimated kinematics of other trials beside their measured force (never the
        trial the machine will then be used on).
    machine : Machine
        The profile whose geometry (``m_s, I, r_1, r_2, alpha, beta``) is kept.
    """
    total = NormalEquations(np.zeros((3, 3)), np.zeros(3), 0)
    for sample in samples:
        total = total + normal_equations(sample, machine)
    return solve_machine(total, machine)
