"""Which way a rail line points: the way the legs extend, the contract's positive displacement.

A line fitted to a joint's track has no sign of its own. The sled carries the hips away from the
working foot on its plate as the legs extend, so the line points away from the foot's triangulated
place (:func:`still_point`); without the foot, the trial starts at rest at the bottom and positions
rise from the start. :func:`~estimation.displacement.rail_displacement` asks :func:`points_backwards`.
"""

from __future__ import annotations

import numpy as np

from .geometry import triangulate_dlt
from .io.calibration import Camera


def stereo_points(cameras: list[Camera], normalised: np.ndarray, confidence: np.ndarray) -> np.ndarray:
    """Weighted DLT of every frame seen by two views (``nan`` rows elsewhere).

    Parameters
    ----------
    cameras : list of Camera
    normalised : ndarray, shape (n_views, n, 2)
        Undistorted normalised image coordinates; ``nan`` where missing.
    confidence : ndarray, shape (n_views, n)
        The observations' weights.
    """
    valid = np.all(np.isfinite(normalised), axis=2) & (confidence > 0)
    return triangulate_dlt(np.stack([c.extrinsic for c in cameras]), normalised, np.where(valid, confidence, 0.0))


def still_point(cameras: list[Camera], normalised: np.ndarray, confidence: np.ndarray) -> np.ndarray | None:
    """The median weighted-DLT triangulation of a joint that stays still (world frame), ``None`` if unseen.

    Parameters
    ----------
    cameras, normalised, confidence
        As :func:`stereo_points` takes them.

    Returns
    -------
    ndarray, shape (3,), or None
        ``None`` where fewer than 3 frames are seen by two views.
    """
    world = stereo_points(cameras, normalised, confidence)
    stereo = np.all(np.isfinite(world), axis=1)
    return np.median(world[stereo], axis=0) if stereo.sum() >= 3 else None


def points_backwards(
    position: np.ndarray,
    middle: np.ndarray,
    direction: np.ndarray,
    extends_from: np.ndarray | None,
    world_to_frame: tuple[np.ndarray, np.ndarray],
) -> bool:
    """Whether a line points the way the legs bend instead of the way they extend.

    Parameters
    ----------
    position : ndarray, shape (n,)
        Each frame's position along ``direction`` (``nan`` where none).
    middle : ndarray, shape (3,)
        The joint's median triangulated point, in the line's frame. (The line's origin may lie
        anywhere along it: a few frames triangulated metres deep move the mean of the points
        flattened across the viewing ray along the line.)
    direction : ndarray, shape (3,)
        The line's direction, in its frame.
    extends_from : ndarray, shape (3,), optional
        The working foot (world frame). The line should point away from it, whenever the recording
        started. Without it, positions should rise from the start: the start is the median of the
        first five usable frames (one noisy first frame flipped a hip's sign), which a recording
        whose first second of frames was dropped places mid-push.
    world_to_frame : (rotation, translation)
        The line's frame, ``X' = rotation X + translation``.
    """
    if extends_from is not None:
        rotation, translation = world_to_frame
        return float(direction @ (middle - (rotation @ extends_from + translation))) < 0.0
    first = np.flatnonzero(np.isfinite(position))[:5]
    return bool(first.size and np.nanmedian(position - np.median(position[first])) < 0)
