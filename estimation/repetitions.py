"""Repetition counting, percent symmetry and the per-repetition table.

The paper (Kim et al. 2018, sec. III-E) zero-centres the smoothed displacement within the
window of interest and counts zero crossings with negative slope (:func:`count_repetitions`
with ``hysteresis=0``). A crossing is a threshold test, so noise near the mean makes
one return count twice; the ``default`` method adds hysteresis (a Schmitt trigger):
a return counts only once the signal has risen above ``+h`` since the last count and then
falls below ``-h``. Percent symmetry is eq. 4.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

#: Flags a therapist looks for (the paper's Discussion: control, breaks, slamming, hyper-extension).
FLAGS = ("break", "incomplete", "slam", "hyperextension")


def _crossings(x: np.ndarray, hysteresis: float) -> np.ndarray:
    """Indices ``i`` where the centred signal counts a downward crossing between samples i and i+1."""
    if hysteresis <= 0:
        return np.flatnonzero((x[:-1] > 0) & (x[1:] <= 0))
    found = []
    armed = False
    below_at = None
    for i, value in enumerate(x):
        if value > hysteresis:
            armed = True
            below_at = None
        elif armed and value <= 0 and below_at is None:
            below_at = i - 1
        if armed and value < -hysteresis:
            found.append(below_at if below_at is not None else i - 1)
            armed = False
            below_at = None
    return np.asarray(found, dtype=int)


def count_repetitions(displacement: np.ndarray, *, hysteresis_fraction: float = 0.0) -> int:
    """Repetitions in a displacement series already cut to the window of interest.

    Parameters
    ----------
    displacement : ndarray
        Smoothed displacement samples in time order (``nan`` are dropped).
    hysteresis_fraction : float
        ``h`` as a fraction of the signal's 5-95 % range; 0 is the paper's plain count.
    """
    x = np.asarray(displacement, dtype=float)
    x = x[np.isfinite(x)]
    if x.size < 2:
        return 0
    centred = x - x.mean()
    low, high = np.percentile(centred, [5, 95])
    return int(_crossings(centred, hysteresis_fraction * (high - low)).size)


def percent_symmetry(reps_right: float | None, reps_left: float | None) -> float | None:
    """Eq. 4: ``100 min(reps_R, reps_L) / max(reps_R, reps_L)``; ``None`` when undefined."""
    if reps_right is None or reps_left is None:
        return None
    larger = max(reps_right, reps_left)
    if larger <= 0:
        return None
    return 100.0 * min(reps_right, reps_left) / larger


@dataclass
class Repetition:
    """One repetition: push from a trough to the peak, return to the next trough."""

    start_s: float
    end_s: float
    range_m: float
    peak_velocity_mps: float
    mean_velocity_mps: float
    peak_force_n: float | None
    mean_power_w: float | None
    knee_angle_deg: float | None = None
    flags: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, object]:
        return {
            "start_s": self.start_s,
            "end_s": self.end_s,
            "duration_s": self.end_s - self.start_s,
            "range_m": self.range_m,
            "peak_velocity_mps": self.peak_velocity_mps,
            "mean_velocity_mps": self.mean_velocity_mps,
            "peak_force_n": self.peak_force_n,
            "mean_power_w": self.mean_power_w,
            "knee_angle_deg": self.knee_angle_deg,
            "flags": list(self.flags),
        }


def repetition_table(
    time_s: np.ndarray,
    displacement: np.ndarray,
    velocity: np.ndarray,
    *,
    force_n: np.ndarray | None = None,
    force_to_rail: float = 1.0,
    hysteresis_fraction: float = 0.1,
    break_s: float = 1.5,
    incomplete_fraction: float = 0.85,
    slam_ratio: float = 1.6,
) -> list[Repetition]:
    """Split a set into repetitions and flag the ones a therapist would look at.

    Each repetition runs from the trough before a rise to the trough after the return
    (found with the same hysteresis as :func:`count_repetitions`).

    Flags
    -----
    ``break``
        More than ``break_s`` at the bottom before the next repetition.
    ``incomplete``
        Range below ``incomplete_fraction`` of the set's best range.
    ``slam``
        Peak return speed above ``slam_ratio`` times the set's median return speed.

    Parameters
    ----------
    force_to_rail : float
        ``cos(alpha + beta)``: the plate force's component along the rail, for power.
    """
    t = np.asarray(time_s, dtype=float)
    x = np.asarray(displacement, dtype=float)
    v = np.asarray(velocity, dtype=float)
    if x.size < 4 or not np.all(np.isfinite(x)):
        return []
    centred = x - x.mean()
    low, high = np.percentile(centred, [5, 95])
    downs = _crossings(centred, hysteresis_fraction * (high - low))
    if downs.size == 0:
        return []
    # Troughs: the minimum between consecutive downward crossings (and before the first).
    bounds = np.concatenate([[0], downs, [x.size - 1]])
    troughs = [int(bounds[k] + np.argmin(x[bounds[k] : bounds[k + 1] + 1])) for k in range(bounds.size - 1)]
    tolerance = 0.02 * float(high - low)
    reps: list[Repetition] = []
    returns: list[float] = []
    for k in range(len(downs)):
        a, b = troughs[k], troughs[k + 1]
        if b <= a + 1:
            continue
        peak = a + int(np.argmax(x[a : b + 1]))
        # The push starts where the signal leaves the trough, the return ends where it gets back.
        start = a + int(np.flatnonzero(x[a : peak + 1] <= x[a] + tolerance)[-1])
        end = peak + int(np.flatnonzero(x[peak : b + 1] <= x[b] + tolerance)[0])
        push = slice(start, peak + 1)
        rep_force = None if force_n is None else float(np.max(force_n[start : end + 1]))
        power = None
        if force_n is not None and peak > start:
            power = float(np.mean(force_n[push] * force_to_rail * v[push]))
        reps.append(
            Repetition(
                start_s=float(t[start]),
                end_s=float(t[end]),
                range_m=float(x[peak] - min(x[start], x[end])),
                peak_velocity_mps=float(np.max(v[push])),
                mean_velocity_mps=float((x[peak] - x[start]) / max(t[peak] - t[start], 1e-9)),
                peak_force_n=rep_force,
                mean_power_w=power,
            )
        )
        returns.append(float(-np.min(v[peak : end + 1])))
    if not reps:
        return reps
    best = max(r.range_m for r in reps)
    median_return = float(np.median(returns))
    for rep, ret in zip(reps, returns, strict=False):
        if rep.range_m < incomplete_fraction * best:
            rep.flags.append("incomplete")
        if median_return > 0 and ret > slam_ratio * median_return:
            rep.flags.append("slam")
    for left, right in itertools.pairwise(reps):
        if right.start_s - left.end_s > break_s:
            left.flags.append("break")
    return reps
