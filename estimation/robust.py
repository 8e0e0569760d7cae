"""Robust statistics of the default method: Tukey's biweight, the scale of 2-D residuals, frames that jump.

Tukey's biweight is the reweighting both robust fits use (Hampel, Ronchetti, Rousseeuw & Stahel,
*Robust Statistics*, 1986: with the tuning constant 4.685 it keeps 95 % efficiency on Gaussian
data). A pixel residual's length is Rayleigh-distributed where each axis is Gaussian, so its
median over ``sqrt(2 ln 2)`` is the per-axis sigma (``scipy.stats.rayleigh``).
"""

from __future__ import annotations

import warnings

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy.stats import rayleigh

TUKEY_C = 4.685
#: Median of a 2-D residual's length in units of its per-axis sigma (a Rayleigh distribution's
#: median, ``sqrt(2 ln 2)``): the robust scale of pixel residual norms.
RAYLEIGH_MEDIAN = float(rayleigh.median())
#: A still joint's frame this many of its own robust sigmas from its running median over
#: :data:`JUMP_WINDOW_S` is not that joint (:func:`without_jumps`): a Gaussian jitter's frame lies
#: that far once in 270,000. The window is three times a detector's longest left-right swap in the
#: robustness check of docs/methods.md (1 s), so the median is the foot's own through a swap. Set
#: before that check, not fitted; the tuning family with swapped feet read the same displacement
#: at 4 and 7 sigmas and lost 0.2 points with 1.5 s (on a first form of the median, padded at the ends).
JUMP_SIGMAS = 5.0
JUMP_WINDOW_S = 3.0
#: Floor of that robust sigma (px), so that no frame within 5 px of the median is a jump (a swap
#: moves the ankle by a foot's length, tens of pixels): a foot seen without noise keeps its sway,
#: which the median, one-sided at the ends, lags by a few pixels.
JUMP_MIN_SIGMA_PX = 1.0


def tukey_weights(standardised: np.ndarray) -> np.ndarray:
    """Biweight ``(1 - (u / c)^2)^2`` for ``|u| < c``, else 0, of residuals over their robust scale."""
    u = np.asarray(standardised) / TUKEY_C
    return np.where(np.abs(u) < 1.0, (1.0 - u * u) ** 2, 0.0)


def median_window_frames(times: np.ndarray, window_s: float) -> int:
    """The odd number of frames (at least 1) a running median over ``window_s`` spans at the median frame step."""
    return max(round(window_s / float(np.median(np.diff(times)))), 1) | 1


def without_jumps(times: np.ndarray, still: np.ndarray, *, window_s: float = JUMP_WINDOW_S) -> np.ndarray:
    """A still joint's pixels with the frames that jump away from it missed (``nan``), per view.

    A detector that swaps left and right places the working foot's ankle on the other foot for a
    fraction of a second, and any detector misplaces a joint now and then: a still foot's image
    only sways. A frame further than :data:`JUMP_SIGMAS` robust sigmas (the median distance over the
    Rayleigh distribution's, as for the rail fits' residuals) from the running median of
    ``window_s`` is left out; the median follows a foot that is moved once and stays.

    Parameters
    ----------
    times : ndarray, shape (n,)
        Frame times (s), increasing.
    still : ndarray, shape (n_views, n, 2)
        The joint's pixels per view, ``nan`` where missed.
    window_s : float
        Width of the running median the frames are measured from.

    Returns
    -------
    ndarray, shape (n_views, n, 2)
        A copy with the frames that jump set to ``nan``; a view seen in fewer than 3 frames is
        left as it is.
    """
    out = np.array(still, dtype=float)
    if times.size < 3:
        return out
    for view in out:
        seen = np.all(np.isfinite(view), axis=1)
        if seen.sum() < 3:
            continue
        distance = np.linalg.norm(view - running_centre(times, view, window_s=window_s), axis=1)
        view[seen & (distance > JUMP_SIGMAS * jitter_sigma(distance[seen]))] = np.nan
    return out


def running_centre(times: np.ndarray, points: np.ndarray, *, window_s: float = JUMP_WINDOW_S) -> np.ndarray:
    """``(n, 2)``: at each frame, the median of ``points`` over the frames seen within ``window_s / 2``.

    Fewer frames near the ends: padding there would repeat the first frame, and a swap at the
    start would then be its own median. A frame is seen where both its coordinates are finite;
    ``nan`` where no frame of the window was seen.
    """
    points = np.asarray(points, dtype=float)
    seen = np.all(np.isfinite(points), axis=1)
    half = median_window_frames(times, window_s) // 2
    padded = np.pad(np.where(seen[:, None], points, np.nan), ((half, half), (0, 0)), constant_values=np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a stretch of a window with no frame seen
        return np.nanmedian(sliding_window_view(padded, 2 * half + 1, axis=0), axis=-1)


def jitter_sigma(distance_px: np.ndarray) -> float:
    """Per-axis sigma (px) of a still joint from its distances to its running median, at least
    :data:`JUMP_MIN_SIGMA_PX`: the median distance over the Rayleigh distribution's."""
    return max(float(np.median(distance_px)) / RAYLEIGH_MEDIAN, JUMP_MIN_SIGMA_PX)
