"""Repetition counting, percent symmetry and the per-repetition table.

A repetition is what the instrumented machine counts: the paper's rule (Kim et al. 2018,
sec. III-E) zero-centres the displacement within the window of interest and tallies the
zero crossings with negative slope (:func:`count_repetitions`). Applied to the encoder it
gives ``reps.measured``; each method estimates that same number from its camera track. A
stutter on the way down that crosses the mean twice counts twice, on the machine as in the
estimate; a failed push that never rises above the window's mean is not counted. The
per-repetition table (:func:`repetition_table`) lists every push of enough prominence and
marks which ones the rule counts: a push it does not count is flagged ``incomplete``.
Percent symmetry is eq. 4.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np
from scipy.signal import find_peaks
from scipy.stats import trim_mean


def _downward_crossings(x: np.ndarray) -> np.ndarray:
    """Indices ``i`` where the centred signal crosses zero downwards between samples i and i+1."""
    return np.flatnonzero((x[:-1] > 0) & (x[1:] <= 0))


def repetition_peaks(x: np.ndarray, *, min_prominence_fraction: float, min_prominence_m: float = 0.0) -> np.ndarray:
    """Indices of the full-extension peaks at least as prominent as a fraction of the 5-95 % range.

    ``min_prominence_m`` is an absolute floor, so that jitter on a motionless sled is not
    a set of tiny repetitions.

    Prominence (``scipy.signal.find_peaks``) is how far a peak stands above the higher of
    the two troughs that separate it from higher ground; a peak at the very end of the
    series with no return after it has little prominence and is not a repetition.
    """
    low, high = np.percentile(x, [5, 95])
    threshold = max(min_prominence_fraction * (high - low), min_prominence_m)
    if threshold <= 0:
        return np.zeros(0, dtype=int)
    peaks, _ = find_peaks(x, prominence=threshold)
    return peaks


def count_repetitions(displacement: np.ndarray, *, hysteresis_m: float = 0.0) -> int:
    """Downward crossings of the mean by a displacement series already cut to the window of interest.

    Parameters
    ----------
    displacement : ndarray
        Displacement samples in time order (``nan`` are dropped).
    hysteresis_m : float
        0 is the paper's rule: a sample above the mean followed by one at or below it. A
        positive band counts a crossing once the signal has been above ``mean + h`` and
        then reaches ``mean - h``, so that noise around the mean is not a repetition.
    """
    x = np.asarray(displacement, dtype=float)
    x = x[np.isfinite(x)]
    if x.size < 2:
        return 0
    centred = x - x.mean()
    if hysteresis_m <= 0:
        return int(_downward_crossings(centred).size)
    state = np.where(centred > hysteresis_m, 1, np.where(centred <= -hysteresis_m, -1, 0))
    state = state[state != 0]
    return int(np.sum((state[:-1] == 1) & (state[1:] == -1)))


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
    #: Whether the machine's rule counts this push (it rises above the window's mean and comes back below it).
    counted: bool = True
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
            "counted": self.counted,
            "flags": list(self.flags),
        }


def repetition_table(
    time_s: np.ndarray,
    displacement: np.ndarray,
    velocity: np.ndarray,
    *,
    force_n: np.ndarray | None = None,
    force_to_rail: float = 1.0,
    min_prominence_fraction: float = 0.25,
    min_prominence_m: float = 0.05,
    break_s: float = 1.5,
    incomplete_fraction: float = 0.85,
    slam_ratio: float = 1.6,
) -> list[Repetition]:
    """Split a set into repetitions and flag the ones a therapist would look at.

    Each repetition runs from the trough before a peak found by :func:`repetition_peaks`
    to the trough after it.

    Flags
    -----
    ``break``
        More than ``break_s`` at the bottom before the next repetition.
    ``incomplete``
        Range below ``incomplete_fraction`` of the set's best range, or a push that the
        machine's rule does not count (``counted`` false: no downward crossing of the mean
        follows it before the next push).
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
    peaks = repetition_peaks(x, min_prominence_fraction=min_prominence_fraction, min_prominence_m=min_prominence_m)
    if peaks.size == 0:
        return []
    low, high = np.percentile(x, [5, 95])
    # Troughs: the minimum before the first peak, between peaks, and after the last.
    bounds = np.concatenate([[0], peaks, [x.size - 1]])
    troughs = [int(bounds[k] + np.argmin(x[bounds[k] : bounds[k + 1] + 1])) for k in range(bounds.size - 1)]
    tolerance = 0.02 * float(high - low)
    crossings = _downward_crossings(x - x.mean())
    reps: list[Repetition] = []
    returns: list[float] = []
    for k, peak in enumerate(peaks):
        a, b = troughs[k], troughs[k + 1]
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
                counted=bool(
                    np.any((crossings >= peak) & (crossings < (peaks[k + 1] if k + 1 < peaks.size else x.size)))
                ),
            )
        )
        returns.append(float(-np.min(v[peak : end + 1])))
    _flag(reps, returns, incomplete_fraction=incomplete_fraction, slam_ratio=slam_ratio, break_s=break_s)
    return reps


def _flag(
    reps: list[Repetition], returns: list[float], *, incomplete_fraction: float, slam_ratio: float, break_s: float
) -> None:
    """Add the ``incomplete``, ``slam`` and ``break`` flags of :func:`repetition_table`."""
    if not reps:
        return
    best = max(r.range_m for r in reps)
    median_return = float(np.median(returns))
    for rep, ret in zip(reps, returns, strict=True):
        if rep.range_m < incomplete_fraction * best or not rep.counted:
            rep.flags.append("incomplete")
        if median_return > 0 and ret > slam_ratio * median_return:
            rep.flags.append("slam")
    for left, right in itertools.pairwise(reps):
        if right.start_s - left.end_s > break_s:
            left.flags.append("break")


def repetition_peaks_on(reps: list[Repetition], time_s: np.ndarray, force_n: np.ndarray) -> list[float | None]:
    """Each repetition's largest finite force of ``force_n`` (at ``time_s``) between its start and end.

    The per-repetition table reads its peaks on the track's output grid; a finer grid of the same
    curve (the spline's 10-ms twin) holds the top of a short push that the output grid steps over.
    """
    time_s, force_n = np.asarray(time_s, dtype=float), np.asarray(force_n, dtype=float)
    peaks: list[float | None] = []
    for rep in reps:
        inside = (time_s >= rep.start_s) & (time_s <= rep.end_s) & np.isfinite(force_n)
        peaks.append(float(np.max(force_n[inside])) if inside.any() else rep.peak_force_n)
    return peaks


#: Share of the counted repetitions cut at each end before the repeatable peak's mean: a quarter,
#: the interquartile mean (:func:`repeatable_peak_force`).
REPEATABLE_TRIM = 0.25


def repeatable_peak_force(reps: list[Repetition] | list[dict]) -> float | None:
    """The set's repeatable peak force: the interquartile mean of the counted repetitions' peak forces.

    The paper's peak is the largest force of the whole window: the one fastest catch of the set,
    an extreme value that moves from week to week with how hard one repetition was slammed. The
    interquartile mean (the mean of the middle half, ``scipy.stats.trim_mean`` cutting a quarter at
    each end; the plain mean below four repetitions) reads what the leg does repetition after
    repetition: like the median, one slammed or one failed repetition of a set does not move it, and
    with near-normal scatter it keeps more of the set's information (asymptotic efficiency about 0.84
    against the median's 0.64; Rosenberger & Gasko 1983, in Hoaglin, Mosteller & Tukey,
    *Understanding Robust and Exploratory Data Analysis*). ``None`` where no counted repetition
    carries a force. Accepts :class:`Repetition` objects or their :meth:`~Repetition.to_dict`.
    """
    values = [
        rep["peak_force_n"] if isinstance(rep, dict) else rep.peak_force_n
        for rep in reps
        if (rep["counted"] if isinstance(rep, dict) else rep.counted)
    ]
    values = [v for v in values if v is not None and np.isfinite(v)]
    return float(trim_mean(values, REPEATABLE_TRIM)) if values else None


def sensor_repeatable_peak(time_s: np.ndarray, displacement_m: np.ndarray, force_n: np.ndarray) -> float | None:
    """:func:`repeatable_peak_force` of a sensor's track and force: the repetitions as the machine counts them.

    The velocity is the track's gradient; the encoder's track and the plate's force, or the
    simulator's true ones, on one grid.
    """
    velocity = np.gradient(displacement_m, time_s)
    return repeatable_peak_force(repetition_table(time_s, displacement_m, velocity, force_n=force_n))
