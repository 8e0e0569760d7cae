"""Keypoints besides the hips that ride the sled, as further measurements of the hips' track.

The backrest rides with the seat, so the shoulders move with the sled. :func:`follows_track` tells
whether a keypoint's rail track follows the hips'; :func:`follower_on_track` turns one that does into
a measurement of that track, its own slow motion taken out (``docs/methods.md``).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.ndimage import median_filter

from .displacement import RailFit
from .robust import median_window_frames

#: A keypoint that rides the sled moves about as far as the hips do: they move 0.8-1.0 times the
#: sled's travel (soft tissue), so a follower's travel may be 0.8 to 1.25 times theirs.
FOLLOWER_SLOPE_RANGE = (0.8, 1.25)
#: ... and its travel must correlate with theirs by at least this: 8-Hz shoulders that do ride with the hips
#: correlate 0.98-0.998 with them on both synthetic families (a stereo camera's noise at 3 m).
FOLLOWER_MIN_CORRELATION = 0.95
#: A follower's slow disagreement with the track, a running median over this long (s), is its own
#: motion (a torso that leans or breathes, tissue that lags differently), not the sled's: only the
#: rest joins the track. Chosen on the tuning family's 505-test cohort at 8 Hz among 0.5, 1 and 2 s
#: (displacement 96.47, 96.49, 96.49 %; force 93.56, 93.62, 93.63 %: the same within 0.1).
FOLLOWER_WINDOW_S = 1.0


def follows_track(
    fit: RailFit,
    position: np.ndarray,
    direction: np.ndarray,
    *,
    slope_range: tuple[float, float] = FOLLOWER_SLOPE_RANGE,
    min_correlation: float = FOLLOWER_MIN_CORRELATION,
) -> bool:
    """Whether another keypoint's rail fit rides the sled with the track ``position`` (m).

    The keypoint's positions, oriented along ``direction``, are regressed on the track's over the
    frames both have (least squares, both centred). It follows where the slope lies in
    ``slope_range`` and the correlation reaches ``min_correlation``: a shoulder against the
    backrest moves with the seat, a torso that leans or a keypoint the detector loses does not.

    Parameters
    ----------
    fit : RailFit
    position : ndarray, shape (n,)
        The track it is compared with (``nan`` where none).
    direction : ndarray, shape (3,)
        The track's rail direction (world frame).
    slope_range, min_correlation : keyword-only
        The acceptance limits (module constants; ``docs/methods.md`` says where they come from).
    """
    own = fit.position_along(direction)
    both = np.isfinite(own) & np.isfinite(position)
    if both.sum() < 3:
        return False
    x, y = position[both] - position[both].mean(), own[both] - own[both].mean()
    spread = float(np.sqrt((x @ x) * (y @ y)))
    if spread <= 0:
        return False
    slope, correlation = float(x @ y / (x @ x)), float(x @ y) / spread
    return slope_range[0] <= slope <= slope_range[1] and correlation >= min_correlation


def residual_scale_px(fit: RailFit) -> float:
    """The fit's typical reprojection residual: the median over its inlier observations (px)."""
    kept = fit.residual_px[fit.inliers & np.isfinite(fit.residual_px)]
    return float(np.median(kept)) if kept.size else float("nan")


def follower_on_track(
    fit: RailFit,
    position: np.ndarray,
    direction: np.ndarray,
    times: np.ndarray,
    *,
    track_scale_px: float,
    window_s: float = FOLLOWER_WINDOW_S,
) -> RailFit | None:
    """Another keypoint's rail fit as a measurement of the track, or ``None`` where it does not follow it.

    Where :func:`follows_track`, the keypoint's positions (oriented along ``direction``) less the
    running median, over ``window_s``, of their difference from ``position``: the track's slow
    motion with the keypoint's frame-to-frame detail. The keypoint then adds what it sees of the
    sled within a second (its noise averages with the hips') and nothing of its own slow motion: on
    the held-out family at 8 Hz, shoulders given a 4-px sway of their own at 0.2 Hz cost the plain
    merge 1.0 point of displacement accuracy and this one none (``docs/methods.md``).

    Parameters
    ----------
    fit : RailFit
    position : ndarray, shape (n,)
        The track (m), ``nan`` where none.
    direction : ndarray, shape (3,)
        The track's rail direction.
    times : ndarray, shape (n,)
        Frame times (s): the running median spans ``window_s`` of median frame intervals.
    track_scale_px : float, keyword-only
        The track's keypoints' residual scale (:func:`residual_scale_px`). A rail fit's information
        counts observations, not their noise, so the follower's is scaled by the square of this over
        its own: a keypoint the detector places twice as loosely as the hips counts a quarter.
    window_s : float, keyword-only
    """
    own_scale = residual_scale_px(fit)
    if not (np.isfinite(own_scale) and own_scale > 0 and np.isfinite(track_scale_px)):
        return None
    if not follows_track(fit, position, direction):
        return None
    own = fit.position_along(direction)
    information = fit.information * (track_scale_px / own_scale) ** 2
    detail = detail_on(own, position, times, window_s=window_s)
    return replace(fit, position=detail, direction=np.asarray(direction, dtype=float), information=information)


def detail_on(own: np.ndarray, reference: np.ndarray, times: np.ndarray, *, window_s: float) -> np.ndarray:
    """``own`` less the running median, over ``window_s``, of its difference from ``reference``.

    The reference's slow motion with ``own``'s frame-to-frame detail. The difference is filled by
    linear interpolation over the frames where either is ``nan``; at least one frame must hold both.

    Parameters
    ----------
    own, reference : ndarray, shape (n,)
    times : ndarray, shape (n,)
        Frame times (s): the running median spans ``window_s`` of median frame intervals.
    window_s : float, keyword-only
    """
    difference = own - reference
    seen = np.isfinite(difference)
    frames = np.arange(difference.size)
    filled = np.interp(frames, frames[seen], difference[seen])
    return own - median_filter(filled, size=median_window_frames(times, window_s), mode="nearest")
