"""Scoring an estimate against an instrumented machine's encoder and force plate.

Ground truth only scores a trial: nothing here feeds back into that trial's estimate.
Error definitions are the result document's (``docs/formats.md``): RMSE, NRMSE as RMSE
over the measured range in the window, and ``|est - meas| / meas`` for counts.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import minimize_scalar
from scipy.signal import correlate, correlation_lags, find_peaks

from .machine import Machine


def encoder_displacement(counts: np.ndarray, machine: Machine) -> np.ndarray:
    """Sled displacement (m) from cumulative quadrature counts, counted from the first sample."""
    counts = np.asarray(counts, dtype=float)
    return (counts - counts[0]) / machine.encoder_counts_per_rev * 2.0 * math.pi * machine.r1_m


def sample_at(sensor_time: np.ndarray, values: np.ndarray, times: np.ndarray, *, offset_s: float = 0.0) -> np.ndarray:
    """Linear interpolation of a sensor series at camera ``times`` (``nan`` outside its span).

    ``offset_s`` is sensor time minus camera time of the same instant.
    """
    at = np.asarray(times) + offset_s
    out = np.interp(at, sensor_time, values)
    out[(at < sensor_time[0]) | (at > sensor_time[-1])] = np.nan
    return out


def rmse(estimate: np.ndarray, measured: np.ndarray) -> float | None:
    """Root-mean-square error over samples where both are finite; ``None`` if there are none."""
    ok = np.isfinite(estimate) & np.isfinite(measured)
    if not ok.any():
        return None
    return float(np.sqrt(np.mean((estimate[ok] - measured[ok]) ** 2)))


def nrmse(estimate: np.ndarray, measured: np.ndarray, *, spread: float | None = None) -> float | None:
    """RMSE divided by the measured range; ``None`` for a flat signal.

    ``spread`` is that range (max - min) of the sensor's own samples in the window, as the result
    document defines it (``docs/formats.md``): a range read off ``measured``, the sensor resampled at
    the estimate's times, misses the peaks between those times, so it would shrink with a coarser
    output grid and make the same error look larger. Without ``spread``, the range of ``measured``
    where both are finite.
    """
    error = rmse(estimate, measured)
    if error is None:
        return None
    if spread is None:
        ok = np.isfinite(estimate) & np.isfinite(measured)
        spread = float(np.ptp(measured[ok]))
    return error / spread if spread > 0 else None


def sensor_range(
    sensor_time: np.ndarray, values: np.ndarray, window: tuple[float, float], *, offset_s: float = 0.0
) -> float | None:
    """Max - min of a sensor's own finite samples inside ``window`` (camera clock); ``None`` if it has none there."""
    values = np.asarray(values)
    inside = in_window(sensor_time, window, offset_s=offset_s) & np.isfinite(values)
    return float(np.ptp(values[inside])) if inside.any() else None


def in_window(sensor_time: np.ndarray, window: tuple[float, float], *, offset_s: float = 0.0) -> np.ndarray:
    """Which of a sensor's samples fall inside ``window`` (camera clock; ``offset_s`` is sensor minus camera)."""
    sensor_time = np.asarray(sensor_time)
    return (sensor_time >= window[0] + offset_s) & (sensor_time <= window[1] + offset_s)


def count_error(estimated: float | None, measured: float | None) -> float | None:
    """``|estimated - measured| / measured``; ``None`` when undefined."""
    if estimated is None or measured is None or measured == 0:
        return None
    return abs(estimated - measured) / measured


def _uniform(times: np.ndarray, values: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    grid = np.arange(times[0], times[-1], step)
    resampled = np.interp(grid, times, values)
    return grid, resampled - resampled.mean()


def estimate_clock_offset(
    camera_time: np.ndarray,
    camera_displacement: np.ndarray,
    sensor_time: np.ndarray,
    sensor_displacement: np.ndarray,
    *,
    max_offset_s: float = 2.0,
    coarse_step_s: float = 0.01,
    candidates: int = 3,
) -> float:
    """Sensor-minus-camera clock offset that best aligns two displacement tracks.

    Both tracks are resampled every ``coarse_step_s`` and cross-correlated
    (``scipy.signal.correlate``, lags by ``correlation_lags``) within ``+-max_offset_s``.
    Repetitions make the correlation periodic, so the ``candidates`` highest peaks are each
    refined by ``scipy.optimize.minimize_scalar`` on the variance of the difference between
    the tracks (the mean removed, so a different zero does not bias the match), and the
    lowest wins.
    """
    ok = np.isfinite(camera_displacement)
    t, x = camera_time[ok], camera_displacement[ok]

    def cost(offset: float) -> float:
        at = t + offset
        inside = (at >= sensor_time[0]) & (at <= sensor_time[-1])
        if inside.sum() < max(10, 0.5 * t.size):
            return math.inf
        d = np.interp(at[inside], sensor_time, sensor_displacement) - x[inside]
        return float(np.var(d))

    camera_grid, camera_x = _uniform(t, x, coarse_step_s)
    sensor_grid, sensor_x = _uniform(sensor_time, sensor_displacement, coarse_step_s)
    correlation = correlate(sensor_x, camera_x, mode="full")
    offsets = sensor_grid[0] - camera_grid[0] + coarse_step_s * correlation_lags(sensor_x.size, camera_x.size)
    allowed = np.abs(offsets) <= max_offset_s
    if not allowed.any():
        return 0.0
    offsets, correlation = offsets[allowed], correlation[allowed]
    peaks, _ = find_peaks(correlation)
    starts = offsets[peaks[np.argsort(correlation[peaks])[::-1][:candidates]]] if peaks.size else offsets[[0, -1]]
    best = (math.inf, 0.0)
    for start in starts:
        low, high = max(start - coarse_step_s, -max_offset_s), min(start + coarse_step_s, max_offset_s)
        found = minimize_scalar(cost, bounds=(low, high), method="bounded", options={"xatol": 1e-4})
        best = min(best, (float(found.fun), float(found.x)))
    return best[1]
