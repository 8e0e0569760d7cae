"""The sled's motion over one 35-s interval and the plate force it takes, simulated on a fine grid.

Motion: pushes, holds, returns and pauses, each a smooth transition - minimum jerk (Flash &
Hogan, *J. Neurosci.* 5, 1985) or an asymmetric profile (a fast rise and a long deceleration,
as loaded human pushes are) - paced and stopped by the leg's capacity at the load.

Force, from the machine's own dynamics (written here, not taken from the estimator): the sled,
the share of the body that rides with it and the pulleys' inertia; the weight stack, which
moves ``r2 / r1`` times the sled and so adds ``m_w (r2/r1)^2`` of inertia; gravity along the
inclined rail; and friction, either Coulomb (smoothed sign) with a viscous term, or Stribeck
(a breakaway force that decays to Coulomb as the sled speeds up).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .families import Family

GRAVITY = 9.80665
DURATION_S = 35.0
FINE_HZ = 500.0


def _min_jerk(tau: np.ndarray) -> np.ndarray:
    return 10 * tau**3 - 15 * tau**4 + 6 * tau**5


def _asymmetric(tau: np.ndarray) -> np.ndarray:
    """A smooth 0 -> 1 transition whose speed peaks at a third of its duration (a beta(2.2, 3.4) velocity)."""
    from scipy.special import betainc  # noqa: PLC0415 - only the held-out family needs it

    return betainc(2.2, 3.4, np.clip(tau, 0.0, 1.0))


PROFILES = {"min_jerk": _min_jerk, "asymmetric": _asymmetric}


@dataclass(frozen=True)
class SetPlan:
    """What the patient does in one interval, on the fine grid."""

    time_s: np.ndarray
    displacement_m: np.ndarray
    flags: dict[str, int]


def _pace(rng: np.random.Generator, family: Family, effort: float, week: int) -> tuple[float, float, float]:
    """Push and return durations at the start of the set, and the set's fatigue."""
    push = 0.72 + 0.55 * effort + rng.normal(0, 0.04)
    ret = 1.05 * push + 0.25 + rng.normal(0, 0.05)
    fatigue = rng.uniform(0.10, 0.30) * (0.6 + effort)
    if family.weekly_pace:
        # Practice: the programme's later weeks are pushed faster and tire less.
        quicker = 1.15 - 0.025 * week
        push, ret, fatigue = push * quicker, ret * quicker, fatigue * (1.3 - 0.05 * week)
    return push, ret, max(fatigue, 0.02)


def sled_motion(
    rng: np.random.Generator,
    family: Family,
    *,
    capacity: float,
    load_fraction: float,
    range_m: float,
    week: int,
    duration_s: float = DURATION_S,
    pause_factor: float = 1.0,
) -> SetPlan:
    """Sled displacement over one interval on a fine grid (``FINE_HZ``).

    Parameters
    ----------
    capacity : float
        The leg's strength relative to a healthy leg (about 0.6-1.05).
    load_fraction : float
        Load on the stack as a fraction of body weight.
    range_m : float
        The patient's full range of motion on this machine.
    duration_s : float
        Length of the recording: the set goes on to its end, and tires over it.
    pause_factor : float
        The rests between repetitions, as a multiple of a healthy leg's: a leg short of endurance
        rests longer and does fewer repetitions at the same strength.
    """
    shape = PROFILES[family.profile]
    t = np.arange(0.0, duration_s + 1.0, 1.0 / FINE_HZ)
    x = np.zeros_like(t)
    effort = load_fraction / 0.5 * (1.25 - capacity)
    push0, ret0, fatigue = _pace(rng, family, effort, week)
    clock = rng.uniform(0.6, 2.0)
    bottom = 0.0
    flags = {"break": 0, "slam": 0, "failed": 0, "stutter": 0}
    did_break = rng.random() < 0.12
    break_at = rng.uniform(10, 24)
    while clock < duration_s + 1.0:
        progress = clock / duration_s
        slow = 1.0 + fatigue * progress
        push = push0 * slow * rng.uniform(0.94, 1.06)
        ret = ret0 * slow * rng.uniform(0.94, 1.06)
        extent = range_m * rng.uniform(0.9, 0.99) * (1.0 - 0.08 * fatigue * progress)
        last = progress > 0.8 and rng.random() < family.failed_last
        if last or rng.random() < family.failed_mid:
            extent *= rng.uniform(*family.failed_range)
            flags["failed"] += 1
        if rng.random() < 0.05:
            ret *= 0.5
            flags["slam"] += 1
        top_hold = rng.uniform(0.03, 0.15)
        pause = rng.uniform(0.12, 0.35) * slow * pause_factor
        if did_break and clock > break_at:
            pause += rng.uniform(2.0, 3.0)
            did_break = False
            flags["break"] += 1
        segments = [(bottom, extent, push), (extent, extent, top_hold)]
        low = rng.uniform(0.0, 0.015)
        if rng.random() < 0.05 + 0.12 * progress:
            # A stutter on the way down: the patient catches the weight and pushes a little.
            mid = extent * rng.uniform(0.35, 0.65)
            bump = rng.uniform(0.02, 0.06)
            segments += [(extent, mid, 0.5 * ret), (mid, mid + bump, 0.3), (mid + bump, low, 0.6 * ret)]
            flags["stutter"] += 1
        else:
            segments.append((extent, low, ret))
        segments.append((low, low, pause))
        for start, end, duration in segments:
            sel = (t >= clock) & (t < clock + duration)
            x[sel] = start + (end - start) * shape((t[sel] - clock) / duration)
            clock += duration
        x[t >= clock] = low
        bottom = low
    return SetPlan(t, x, flags)


def machine_count(displacement: np.ndarray) -> int:
    """The instrumented machine's repetition rule (Kim et al. 2018, sec. III-E) on the true track:
    downward crossings of the window's mean."""
    centred = displacement - displacement.mean()
    return int(np.sum((centred[:-1] > 0) & (centred[1:] <= 0)))


def true_force(
    t: np.ndarray,
    x: np.ndarray,
    family: Family,
    *,
    patient_mass_kg: float,
    weight_mass_kg: float,
    hidden: dict[str, float],
) -> np.ndarray:
    """Force normal to the foot plate (N) for the sled's motion ``x(t)``.

    ``hidden`` holds what no spec sheet gives: ``moving_mass_fraction``, ``friction_n``,
    ``viscous_ns_per_m`` and, for Stribeck friction, ``breakaway_n`` and ``stribeck_mps``.
    """
    m = family.machine
    v = np.gradient(x, t)
    a = np.gradient(v, t)
    ratio = m["r2_m"] / m["r1_m"]
    beta, alpha = math.radians(m["beta_deg"]), math.radians(m["alpha_deg"])
    moving = hidden["moving_mass_fraction"] * patient_mass_kg + m["sled_mass_kg"]
    inertia = moving + m["pulley_inertia_kgm2"] / m["r1_m"] ** 2 + weight_mass_kg * ratio**2
    if family.stribeck:
        decay = np.exp(-((v / hidden["stribeck_mps"]) ** 2))
        level = hidden["friction_n"] + (hidden["breakaway_n"] - hidden["friction_n"]) * decay
        friction = level * np.tanh(v / 0.01) + hidden["viscous_ns_per_m"] * v
    else:
        friction = hidden["friction_n"] * np.tanh(v / 0.05) + hidden["viscous_ns_per_m"] * v
    along = inertia * a + ratio * weight_mass_kg * GRAVITY + moving * GRAVITY * math.sin(beta) + friction
    return along / math.cos(alpha + beta)


def full_range(thigh: float, shank: float) -> float:
    """Sled travel from a 90-degree knee to a 170-degree knee with the ankle 45 degrees off the rail."""
    rest = math.hypot(thigh, shank)
    reach = math.sqrt(thigh**2 + shank**2 - 2 * thigh * shank * math.cos(math.radians(170)))
    c = math.cos(math.radians(45.0))
    return -rest * c + math.sqrt((rest * c) ** 2 - rest**2 + reach**2)
