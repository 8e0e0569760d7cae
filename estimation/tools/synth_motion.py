"""The synthetic cohort's physics: a set of repetitions on the sled, and the plate force it takes.

Minimum-jerk pushes and returns (Flash & Hogan, *J. Neurosci.* 5, 1985) of a range set by
the leg's length, paced and stopped by the patient's capacity at the load; the force from
the machine's dynamics with the stack's inertia, friction and the moving share of the body.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..force import FRICTION_VELOCITY_MPS, G
from ..machine import Machine

DURATION_S = 35.0
_FINE_HZ = 500.0


def _min_jerk(tau: np.ndarray) -> np.ndarray:
    return 10 * tau**3 - 15 * tau**4 + 6 * tau**5


@dataclass(frozen=True)
class SetPlan:
    """What the patient does in one 35-s interval."""

    time_s: np.ndarray
    displacement_m: np.ndarray
    reps: int
    flags: dict[str, int]


def sled_motion(rng: np.random.Generator, *, capacity: float, load_fraction: float, range_m: float) -> SetPlan:
    """Sled displacement over one interval on a fine grid.

    Parameters
    ----------
    capacity : float
        The leg's strength relative to a healthy leg (about 0.6-1.05).
    load_fraction : float
        Load on the stack as a fraction of body weight.
    range_m : float
        The patient's full range of motion on this machine.
    """
    t = np.arange(0.0, DURATION_S + 1.0, 1.0 / _FINE_HZ)
    x = np.zeros_like(t)
    effort = load_fraction / 0.5 * (1.25 - capacity)
    push0 = 0.72 + 0.55 * effort + rng.normal(0, 0.04)
    ret0 = 1.05 * push0 + 0.25 + rng.normal(0, 0.05)
    fatigue = rng.uniform(0.10, 0.30) * (0.6 + effort)
    clock = rng.uniform(0.6, 2.0)
    bottom = 0.0
    reps = 0
    flags = {"break": 0, "slam": 0, "incomplete": 0, "stutter": 0}
    did_break = rng.random() < 0.12
    break_at = rng.uniform(10, 24)
    while clock < DURATION_S + 1.0:
        progress = clock / DURATION_S
        slow = 1.0 + fatigue * progress
        push = push0 * slow * rng.uniform(0.94, 1.06)
        ret = ret0 * slow * rng.uniform(0.94, 1.06)
        extent = range_m * rng.uniform(0.9, 0.99) * (1.0 - 0.08 * fatigue * progress)
        if progress > 0.8 and rng.random() < 0.25:
            extent *= rng.uniform(0.55, 0.8)
            flags["incomplete"] += 1
        if rng.random() < 0.05:
            ret *= 0.5
            flags["slam"] += 1
        top_hold = rng.uniform(0.03, 0.15)
        pause = rng.uniform(0.12, 0.35) * slow
        if did_break and clock > break_at:
            pause += rng.uniform(2.0, 3.0)
            did_break = False
            flags["break"] += 1
        segments = ((bottom, extent, push), (extent, extent, top_hold))
        low = rng.uniform(0.0, 0.015)
        if rng.random() < 0.05 + 0.12 * progress:
            # A stutter on the way down: the patient catches the weight and pushes a little.
            mid = extent * rng.uniform(0.35, 0.65)
            bump = rng.uniform(0.02, 0.06)
            segments += ((extent, mid, 0.5 * ret), (mid, mid + bump, 0.3), (mid + bump, low, 0.6 * ret))
            flags["stutter"] += 1
        else:
            segments += ((extent, low, ret),)
        segments += ((low, low, pause),)
        for start, end, duration in segments:
            sel = (t >= clock) & (t < clock + duration)
            x[sel] = start + (end - start) * _min_jerk((t[sel] - clock) / duration)
            clock += duration
        x[t >= clock] = low
        bottom = low
        if clock - pause <= DURATION_S:
            reps += 1
    return SetPlan(t, x, reps, flags)


def true_force(
    t: np.ndarray,
    x: np.ndarray,
    *,
    machine: Machine,
    patient_mass_kg: float,
    weight_mass_kg: float,
    moving_fraction: float,
    friction_n: float,
    viscous: float,
) -> np.ndarray:
    """Foot-plate force of the complete model (``estimation.force``) with the true parameters."""
    v = np.gradient(x, t)
    a = np.gradient(v, t)
    ratio = machine.r2_m / machine.r1_m
    moving = moving_fraction * patient_mass_kg + machine.sled_mass_kg
    inertia = moving + machine.pulley_inertia_kgm2 / machine.r1_m**2 + weight_mass_kg * ratio**2
    along = (
        inertia * a
        + ratio * weight_mass_kg * G
        + moving * G * math.sin(machine.beta)
        + friction_n * np.tanh(v / FRICTION_VELOCITY_MPS)
        + viscous * v
    )
    return along / math.cos(machine.alpha + machine.beta)


def full_range(thigh: float, shank: float) -> float:
    """Sled travel from a 90-degree knee to a 170-degree knee with the ankle 45 degrees off the rail."""
    rest = math.hypot(thigh, shank)
    reach = math.sqrt(thigh**2 + shank**2 - 2 * thigh * shank * math.cos(math.radians(170)))
    # |rest * u + s * r| = reach with the angle between u (ankle->hip) and r (rail) of 45 degrees
    c = math.cos(math.radians(45.0))
    return -rest * c + math.sqrt((rest * c) ** 2 - rest**2 + reach**2)
