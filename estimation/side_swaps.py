"""Frames where a pose detector labelled the body mirror-wise, put back, read off the working foot.

A camera beside the machine sees both legs in profile, and 2-D pose detectors now and then label
the whole body left for right for a fraction of a second. Pose2Sim repairs the same failure with
many cameras by triangulating both labellings and keeping the one the views agree on
(``handle_LR_swap``); two cameras 12 cm apart agree on either. The leg press gives a surer cue:
the working foot stands still on its plate, and the other foot rests elsewhere, on the seat that
carries it or on the floor. A frame of a view whose working ankle lies far from where that foot
stands, while the other ankle lies right there and the knees stand the other way round, is
mirrored, and every left-right pair of that frame is swapped back. A detector that misplaces only
the ankle, or swaps only the feet, leaves the frame as it is (:func:`~estimation.robust.without_jumps`
then misses the foot).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .io import JOINT_INDEX, TrialData
from .kinematics import joint_pixels
from .robust import JUMP_SIGMAS, JUMP_WINDOW_S, jitter_sigma, running_centre

#: The joints a detector labels by side; a mirrored frame swaps each pair.
SIDE_PAIRS = ("hip", "knee", "ankle", "shoulder")


def mirrored_frames(
    times: np.ndarray,
    ankles: tuple[np.ndarray, np.ndarray],
    knees: tuple[np.ndarray, np.ndarray],
    *,
    window_s: float = JUMP_WINDOW_S,
) -> np.ndarray:
    """Frames whose labels a detector mirrored: the ankles say so, and the knees agree.

    The ankles: the other ankle's label sits where the working foot stands and the working
    ankle's does not, both measured from the working ankle's running median over ``window_s``
    (:func:`~estimation.robust.running_centre`) in units of its robust sigma
    (:func:`~estimation.robust.jitter_sigma`), with the jump gate's :data:`~estimation.robust.JUMP_SIGMAS`.
    The knees: the vector from the other knee to the working one points against its course over
    the frames the ankles leave as they are (:func:`_knees_agree`); a detector that swapped only
    the feet leaves it as it was. Where a knee was missed in such a frame, the ankles decide.

    Parameters
    ----------
    times : ndarray, shape (n,)
        Frame times (s), increasing.
    ankles, knees : (ndarray, ndarray), each of shape (n_views, n, 2)
        The working leg's and the other leg's pixels per view, ``nan`` where missed.
    window_s : float
        Width of the running median.

    Returns
    -------
    ndarray of bool, shape (n_views, n)
        The mirrored frames; none in a view that saw the working foot in fewer than 3 frames, and
        none where either ankle was missed.
    """
    shapes = {np.shape(points) for points in (*ankles, *knees)}
    if len(shapes) != 1:
        raise ValueError(f"ankle and knee pixels differ in shape: {sorted(shapes)}")
    mirrored = np.zeros(shapes.pop()[:2], dtype=bool)
    if times.size < 3:
        return mirrored
    for view in range(mirrored.shape[0]):
        own, theirs = (np.asarray(a[view], dtype=float) for a in ankles)
        seen = np.all(np.isfinite(own), axis=1)
        if seen.sum() < 3:
            continue
        centre = running_centre(times, own, window_s=window_s)
        own_distance = np.linalg.norm(own - centre, axis=1)
        gate = JUMP_SIGMAS * jitter_sigma(own_distance[seen])
        with np.errstate(invalid="ignore"):
            candidate = seen & (own_distance > gate) & (np.linalg.norm(theirs - centre, axis=1) <= gate)
        if candidate.any():
            mirrored[view] = candidate & _knees_agree(
                times, candidate, *(np.asarray(k[view], dtype=float) for k in knees)
            )
    return mirrored


def _knees_agree(times: np.ndarray, candidate: np.ndarray, working: np.ndarray, other: np.ndarray) -> np.ndarray:
    """Where the knees stand the other way round than over the other frames (True where either is unseen).

    The vector from the other knee to the working one, interpolated over the frames left as they
    are, and the frame's own: a mirrored frame turns it round, a frame whose knees stand as they
    were keeps its direction.
    """
    between = working - other
    kept = np.all(np.isfinite(between), axis=1) & ~candidate
    if kept.sum() < 2:
        return np.ones_like(candidate)
    expected = np.column_stack([np.interp(times, times[kept], between[kept, axis]) for axis in (0, 1)])
    with np.errstate(invalid="ignore"):
        return ~(np.sum(between * expected, axis=1) > 0)


def with_sides_restored(data: TrialData) -> tuple[TrialData, int]:
    """The trial with its mirrored frames (:func:`mirrored_frames`) swapped back, and how many there were.

    The working leg is ``data.trial.leg``. A trial that tracks an ankle has no still foot to read,
    and is returned as it is.
    """
    leg = data.trial.leg
    other = "right" if leg == "left" else "left"
    if data.trial.joint.startswith("ankle"):
        return data, 0
    ankles, knees = (
        tuple(joint_pixels(data, f"{part}_{side}")[0] for side in (leg, other)) for part in ("ankle", "knee")
    )
    mirrored = mirrored_frames(data.keypoints.times, ankles, knees)
    if not mirrored.any():
        return data, 0
    views = data.keypoints.views
    restored = dict(views)
    for name, frames in zip((camera.name for camera in data.cameras), mirrored, strict=True):
        view = views[name].copy()
        for part in SIDE_PAIRS:
            left, right = JOINT_INDEX[f"{part}_left"], JOINT_INDEX[f"{part}_right"]
            view[frames, left], view[frames, right] = views[name][frames, right], views[name][frames, left]
        restored[name] = view
    return replace(data, keypoints=replace(data.keypoints, views=restored)), int(mirrored.sum())
