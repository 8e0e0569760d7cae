"""The rail's distance from the camera, how well one recording holds it, and what the machine's other trials say.

A stereo camera reads depth from disparity, ``Z = f B / d``, so a bias of ``delta`` pixels in the
views' disparity scales every triangulated point, and with it the track, by about ``1 - delta / d``:
at 4 m with a 12-cm baseline and a 700-px focal length ``d`` is 21 px, and one pixel is 5 % of the
travel. A keypoint detector's slow per-view bias (clothing, a person box that wanders) moves every
keypoint of a view together, and its mean over a 35-s recording is such a bias; the recording cannot
see it, because the motion it leaves is the whole body's.

What it can see is how much the bias wanders: the working foot stands still, so the difference of
the two views' foot positions along the baseline is that bias less its own mean, plus the foot's
noise. :func:`drift_mean_error_px` fits an exponential covariance (a first-order Gauss-Markov drift
and a white nugget) to that difference's variogram and returns the standard error of its mean over
the recording; :func:`rail_depth` turns it into the depth's standard error.

The camera stays beside the same machine from trial to trial, so the trials of one machine hold its
rail's depth many times over. :func:`depth_prior` estimates, by the method of moments, the depth's
mean and the spread of the true depths (a camera moved between sessions, a patient seated
otherwise) beyond what the trials' own errors explain; :func:`depth_gain` is each trial's scale
towards the empirical-Bayes posterior depth (James & Stein 1961; Efron & Morris, *JASA* 70, 1975). A
machine whose trials spread no more than their errors say shrinks every trial to the mean; one whose
camera moves keeps each trial near its own reading.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import curve_fit
from scipy.stats import median_abs_deviation

from .io.calibration import Camera

#: Longest lag of the variogram that the drift's covariance is fitted to (s): a few of the drift's
#: time constants, and a third of a 35-s recording, so that each lag has many pairs of frames.
VARIOGRAM_MAX_LAG_S = 12.0
#: Fewest frames with the foot seen by both views to read the drift.
MIN_FOOT_FRAMES = 40


@dataclass(frozen=True)
class RailDepth:
    """A trial's rail depth: the hips' rail lines' mean distance from the first camera (m), and its standard error."""

    depth_m: float
    standard_error_m: float


def drift_mean_error_px(times: np.ndarray, deviation: np.ndarray) -> float:
    """Standard error (px) of the mean of a drifting bias over a recording, from its variogram.

    The semivariogram ``g(h) = mean((x(t + h) - x(t))^2) / 2`` does not depend on the unknown mean,
    so it is fitted by least squares with ``g(h) = n + s (1 - exp(-h / tau))`` over lags up to
    :data:`VARIOGRAM_MAX_LAG_S` (a nugget ``n`` of white noise and an exponential covariance of sill
    ``s``; Cressie, *Statistics for Spatial Data*, 1993, sec. 2.3). The mean over a recording of
    length ``T`` of that process has variance ``2 s r (1 - r (1 - exp(-1 / r))) + n / N`` with
    ``r = tau / T`` and ``N`` samples.

    Parameters
    ----------
    times : ndarray, shape (n,)
        Sample times (s), increasing; the lags are counted in samples of their median spacing.
    deviation : ndarray, shape (n,)
        The bias less any constant, finite.

    Raises
    ------
    ValueError
        Fewer than :data:`MIN_FOOT_FRAMES` samples, or shapes that differ.
    RuntimeError
        The least-squares fit did not converge.
    """
    times, deviation = np.asarray(times, dtype=float), np.asarray(deviation, dtype=float)
    if times.shape != deviation.shape or times.size < MIN_FOOT_FRAMES:
        raise ValueError(f"need at least {MIN_FOOT_FRAMES} samples of matching times, got {deviation.shape}")
    step = float(np.median(np.diff(times)))
    duration = times.size * step
    lags = np.arange(1, max(2, min(int(VARIOGRAM_MAX_LAG_S / step), times.size // 3)) + 1)
    semivariance = np.array([0.5 * np.mean((deviation[k:] - deviation[:-k]) ** 2) for k in lags])
    spacing = lags * step

    def model(h: np.ndarray, nugget: float, sill: float, tau: float) -> np.ndarray:
        return nugget + sill * (1.0 - np.exp(-h / tau))

    start = [0.5 * semivariance[0], max(semivariance[-1], 1e-12), 2.0]
    bounds = ([0.0, 0.0, step], [np.inf, np.inf, 10.0 * duration])
    (nugget, sill, tau), _ = curve_fit(model, spacing, semivariance, p0=start, bounds=bounds)
    r = tau / duration
    variance = 2.0 * sill * r * (1.0 - r * (1.0 - np.exp(-1.0 / r))) + nugget / times.size
    return float(np.sqrt(variance))


def rail_depth(
    cameras: list[Camera],
    lines: Sequence[tuple[np.ndarray, np.ndarray]],
    times: np.ndarray,
    foot_pixels: np.ndarray,
) -> RailDepth | None:
    """The rail lines' mean distance from the first camera and its standard error from the foot's drift.

    Parameters
    ----------
    cameras : list of Camera
        The two calibrated views (world frame of the calibration).
    lines : sequence of (origin, direction)
        The fitted rail lines (world frame), one per keypoint that rides the rail.
    times : ndarray, shape (n,)
        Frame times (s).
    foot_pixels : ndarray, shape (2, n, 2)
        The working foot's pixels per view (``nan`` where missed): it stands still.

    Returns
    -------
    RailDepth or None
        ``None`` without two views, with the foot seen by both in fewer than
        :data:`MIN_FOOT_FRAMES` frames, or where the drift's covariance cannot be fitted.
    """
    if len(cameras) != 2 or foot_pixels.shape[:2] != (2, np.asarray(times).size):
        return None
    first, second = cameras
    distances = []
    for origin, direction in lines:
        offset = origin - first.centre
        distances.append(float(np.linalg.norm(offset - (offset @ direction) * direction)))
    depth = float(np.mean(distances))
    # The baseline's direction in the first view's image: the direction in which disparity is read.
    baseline = first.rotation @ (second.centre - first.centre)
    along = baseline[:2] / np.linalg.norm(baseline[:2])
    times = np.asarray(times, dtype=float)
    seen = np.all(np.isfinite(foot_pixels), axis=(0, 2))
    if seen.sum() < MIN_FOOT_FRAMES:
        return None
    disparity = (foot_pixels[0, seen] - foot_pixels[1, seen]) @ along
    try:
        error_px = drift_mean_error_px(times, np.interp(times, times[seen], disparity - np.median(disparity)))
    except RuntimeError:
        return None
    # Z = f B / d, so dZ = Z^2 dd / (f B).
    focal = float(first.matrix[0, 0])
    return RailDepth(depth, depth**2 * error_px / (focal * float(np.linalg.norm(baseline))))


def depth_prior(depths: Sequence[RailDepth]) -> tuple[float, float] | None:
    """The machine's rail depth (m) and the spread of its trials' true depths beyond their errors (m).

    The median depth, and ``sqrt(max(0, mad^2 - median(se^2)))``: the trials' robust variance
    (``scipy.stats.median_abs_deviation``, normal-consistent) less the typical variance of their own
    errors. ``None`` for fewer than three trials.
    """
    if len(depths) < 3:
        return None
    values = np.array([d.depth_m for d in depths])
    errors = np.array([d.standard_error_m for d in depths])
    spread = median_abs_deviation(values, scale="normal") ** 2 - float(np.median(errors**2))
    return float(np.median(values)), float(np.sqrt(max(spread, 0.0)))


def depth_gain(depth: RailDepth | None, *, mean_m: float | None, spread_m: float | None) -> float:
    """The scale that takes a trial's track to the posterior rail depth: ``posterior / depth_m``.

    The posterior depth is ``mean + w (depth - mean)`` with ``w = spread^2 / (spread^2 + se^2)``;
    1 where the trial has no depth or the machine no prior.
    """
    if depth is None or mean_m is None or spread_m is None:
        return 1.0
    total = spread_m**2 + depth.standard_error_m**2
    weight = spread_m**2 / total if total > 0 else 1.0
    return (mean_m + weight * (depth.depth_m - mean_m)) / depth.depth_m
