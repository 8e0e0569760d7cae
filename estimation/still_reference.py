"""Image motion that a view's keypoints share, read off the working foot, which stands still on the foot plate.

A camera that sways on its tripod, a zoom or rolling-shutter wobble, or a detector whose output
shifts with the whole image moves every keypoint of a view together, slowly, and the hips' track
with them: the smoother keeps what is slow. On the leg press the working foot rests on the fixed
foot plate while the seat carries the hips, so the foot's own image motion is that shared motion
plus its noise. :func:`still_joint_motion` reads it off the foot, per view, as a running median of
the foot's deviation from its median position; :func:`shared_part` scales it by the share the
tracked joints have in common with it, and the caller subtracts that only where the views then
agree better (:mod:`estimation.methods.default`), so a rig without shared motion, whose foot would
only add noise, keeps its track.

A foot that moves with the hips is no reference: a heel that lifts with the push, or a detector
that places the ankle by the knee's angle. A view whose foot motion correlates with the tracked
joint's own motion by more than :data:`MAX_MOTION_CORRELATION` gives none.

Some of the shared motion is fast: a top-down detector places every keypoint within a person box
that itself jitters from frame to frame. The running median leaves that part in the foot's
remainder (:func:`fast_motion`), mixed with the foot's own noise, and :func:`shared_part` scales
it the same way, by what the trial itself shows.

Where the resting foot stands still too (on the floor or the frame, not carried by the seat), it
is a second reading of the same shared motion with its own noise: :func:`still_reference` averages
it in with the working foot, which about halves the reference's own noise and so raises the share
:func:`shared_part` can take out. A patient may shift that foot once or twice, so it joins only
with its detail within a second of the working foot's, as the shoulders join the hips'.

A side view shows both legs in profile, and pose detectors swap their left and right now and then:
for a fraction of a second the working foot's ankle is placed on the other foot, which the seat
carries. A still foot only sways, so :func:`~estimation.robust.without_jumps` misses each
candidate's frames that lie far from its running median before anything is read off it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import median_filter

from .displacement import first_principal_axis
from .followers import FOLLOWER_WINDOW_S, detail_on
from .robust import median_window_frames, without_jumps

#: Width of the running median (s). Chosen on the tuning family's 505-test cohort at 8 Hz among
#: 0.5, 1, 2 and 4 s (docs/methods.md): shared motion slower than this is followed, a single
#: mis-detected foot is not.
WINDOW_S = 0.5
#: A foot whose motion follows the tracked joint's this closely (absolute correlation, along
#: the joint's main direction of travel in the image) is moving, not still.
MAX_MOTION_CORRELATION = 0.5
#: Fewest frames with the foot seen, per view, to read its motion.
MIN_FRAMES = 10


def still_joint_motion(
    times: np.ndarray, still: np.ndarray, tracked: np.ndarray, *, window_s: float = WINDOW_S
) -> np.ndarray | None:
    """The image motion shared by a view's keypoints, per view, from a joint that stands still.

    Parameters
    ----------
    times : ndarray, shape (n,)
        Frame times (s), increasing.
    still : ndarray, shape (n_views, n, 2)
        Pixels of the joint that stands still in the world (the working foot's ankle); ``nan``
        where missed.
    tracked : ndarray, shape (n_views, n, 2)
        Pixels of the joint whose track is wanted, for the check that the still joint does not
        move with it.
    window_s : float
        Width of the running median.

    Returns
    -------
    ndarray, shape (n_views, n, 2), or None
        The shared motion to subtract from every keypoint of each view, in pixels; ``None`` when
        some view saw the still joint in fewer than :data:`MIN_FRAMES` frames, or it moves with
        the tracked joint.
    """
    times = np.asarray(times, dtype=float)
    if still.shape != tracked.shape or still.ndim != 3 or still.shape[1] != times.size or still.shape[2] != 2:
        raise ValueError(f"still {still.shape} and tracked {tracked.shape} must both be (n_views, {times.size}, 2)")
    if times.size < 2:
        return None
    width = median_window_frames(times, window_s)
    motion = np.zeros(still.shape)
    for view, (foot, joint) in enumerate(zip(still, tracked, strict=True)):
        deviation, seen = _deviation(foot)
        if seen.sum() < MIN_FRAMES:
            return None
        filled = np.column_stack([np.interp(times, times[seen], deviation[seen, k]) for k in range(2)])
        motion[view] = median_filter(filled, size=(width, 1), mode="nearest")
        if _moves_with(motion[view], joint):
            return None
    return motion


@dataclass(frozen=True)
class StillReference:
    """What :func:`still_reference` found: the reference, its slow motion and which candidates it holds."""

    #: ``(n_views, n, 2)``: the one kept candidate's pixels less its jumps
    #: (:func:`~estimation.robust.without_jumps`), or the kept candidates' mean deviation (``nan``
    #: where none saw the frame).
    pixels: np.ndarray
    #: ``(n_views, n, 2)``: its slow motion, :func:`still_joint_motion` of ``pixels``.
    motion: np.ndarray
    #: Indices of the kept candidates, in the order given.
    kept: tuple[int, ...]


def still_reference(times: np.ndarray, candidates: list[np.ndarray], tracked: np.ndarray) -> StillReference | None:
    """One still reference, per view, from the candidate joints that stand still.

    Each candidate's frames that jump away from it are missed first
    (:func:`~estimation.robust.without_jumps`). Each candidate is kept where
    :func:`still_joint_motion` reads a motion off it: seen in enough frames by every view, and not
    moving with the tracked joint (a resting foot that the seat carries moves with the hips, and is
    left out). Each kept candidate after the first is taken as its deviation from its median
    position less the running median, over :data:`~estimation.followers.FOLLOWER_WINDOW_S`, of its
    difference from the first's: a foot moved once steps away and stays, and the running median
    follows the step. The deviations are averaged frame by frame over the candidates that saw the
    frame: each holds the view's shared motion, and their own noise averages down.

    Parameters
    ----------
    times : ndarray, shape (n,)
        Frame times (s), increasing.
    candidates : list of ndarray, shape (n_views, n, 2)
        Pixels of the joints that may stand still, the most trusted first (the working foot);
        ``nan`` where missed.
    tracked : ndarray, shape (n_views, n, 2)
        Pixels of the joint whose track is wanted.

    Returns
    -------
    StillReference or None
        ``None`` where no candidate stands still, or where their mean's motion is refused as a
        single candidate's would be.
    """
    candidates = [without_jumps(times, joint) for joint in candidates]
    motions = [still_joint_motion(times, joint, tracked) for joint in candidates]
    indices = tuple(k for k, motion in enumerate(motions) if motion is not None)
    if len(indices) <= 1:
        return StillReference(candidates[indices[0]], motions[indices[0]], indices) if indices else None
    first, *others = (np.stack([_deviation(view)[0] for view in candidates[k]]) for k in indices)
    deviations = np.stack([first, *(_following(times, deviation, first) for deviation in others)])
    seen = np.isfinite(deviations)
    count = seen.sum(axis=0)
    total = np.where(seen, deviations, 0.0).sum(axis=0)
    pooled = np.where(count > 0, total / np.maximum(count, 1), np.nan)
    motion = still_joint_motion(times, pooled, tracked)
    return None if motion is None else StillReference(pooled, motion, indices)


def _following(times: np.ndarray, deviation: np.ndarray, first: np.ndarray) -> np.ndarray:
    """``deviation`` re-centred on ``first``, per view and axis (:func:`~estimation.followers.detail_on`).

    A foot that is moved once (a patient who shifts the resting foot) steps away from the first
    candidate and stays there; the running median follows the step, so only the two feet's
    frame-to-frame detail differs, as the shoulders' does from the hips'. ``nan`` in a view where the
    two were seen together in fewer than :data:`MIN_FRAMES` frames.
    """
    out = np.full(deviation.shape, np.nan)
    for view in range(deviation.shape[0]):
        both = np.all(np.isfinite(deviation[view] - first[view]), axis=1)
        if both.sum() >= MIN_FRAMES:
            out[view] = np.column_stack(
                [
                    detail_on(deviation[view, :, k], first[view, :, k], times, window_s=FOLLOWER_WINDOW_S)
                    for k in range(2)
                ]
            )
    return out


def fast_motion(still: np.ndarray, motion: np.ndarray) -> np.ndarray:
    """What the running median leaves of the still joint's deviation, per view; 0 where it was missed.

    Per-frame jitter the view's keypoints share (a top-down detector's person box) plus the joint's
    own noise.

    Parameters
    ----------
    still : ndarray, shape (n_views, n, 2)
        Pixels of the still joint (``nan`` where missed).
    motion : ndarray, shape (n_views, n, 2)
        Its slow motion, :func:`still_joint_motion`'s output.
    """
    if still.shape != motion.shape:
        raise ValueError(f"still {still.shape} and motion {motion.shape} must match")
    fast = np.zeros(still.shape)
    for view in range(still.shape[0]):
        deviation, seen = _deviation(still[view])
        fast[view] = np.where(seen[:, None], deviation - motion[view], 0.0)
    return fast


def _deviation(foot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One view's still-joint pixels less their median over the frames that saw it, and those frames."""
    seen = np.all(np.isfinite(foot), axis=1)
    if not seen.any():
        return np.full(foot.shape, np.nan), seen
    return foot - np.median(foot[seen], axis=0), seen


def shared_part(motion: np.ndarray, residuals: list[np.ndarray], across: list[np.ndarray]) -> np.ndarray:
    """A view's motion read off the still joint, scaled per view by how much the tracked joints share it.

    The still joint's slow and fast motion (:func:`still_joint_motion`, :func:`fast_motion`) each
    hold the view's shared motion and the joint's own noise through the filter. The gain ``g`` is
    the least-squares gain of the tracked joints' residuals from their fitted track on ``motion``,
    both read across the track's image direction: there the fit absorbs nothing of either, so ``g``
    estimates ``cov(shared, motion) / var(motion)``, the Wiener gain of the shared part given what
    the still joint shows (Wiener 1949), clipped to 0..1. A view whose joints share none of it gets
    ``g`` near 0 and keeps its keypoints; a camera that sways far more than the foot's noise, ``g``
    near 1.

    Parameters
    ----------
    motion : ndarray, shape (n_views, n, 2)
        The still joint's motion (pixels), finite.
    residuals : list of ndarray, shape (n_views, n, 2)
        Each tracked joint's pixel residual from its fitted track (observed less predicted, with
        whatever was already taken out), ``nan`` for observations not to use.
    across : list of ndarray, shape (n_views, n, 2)
        Unit image directions square to each joint's track at each observation.

    Returns
    -------
    ndarray, shape (n_views, n, 2)
        ``g motion`` per view: what to take out of every keypoint of that view.
    """
    if len(residuals) != len(across) or any(r.shape != motion.shape for r in (*residuals, *across)):
        raise ValueError(f"each residual and direction must be shaped as the motion {motion.shape}")
    scaled = np.zeros(motion.shape)
    for view in range(motion.shape[0]):
        shared = own = 0.0
        for residual, normal in zip(residuals, across, strict=True):
            r, m = np.sum(residual[view] * normal[view], axis=1), np.sum(motion[view] * normal[view], axis=1)
            both = np.isfinite(r) & np.isfinite(m)
            shared += float(r[both] @ m[both])
            own += float(m[both] @ m[both])
        scaled[view] = (float(np.clip(shared / own, 0.0, 1.0)) if own > 0 else 0.0) * motion[view]
    return scaled


def _moves_with(motion: np.ndarray, joint: np.ndarray) -> bool:
    """Whether ``motion`` correlates with the joint's travel along its first principal direction."""
    seen = np.all(np.isfinite(joint), axis=1)
    if seen.sum() < MIN_FRAMES:
        return False
    centre, direction = first_principal_axis(joint[seen])
    travel, along = (joint[seen] - centre) @ direction, motion[seen] @ direction
    if np.std(along) == 0 or np.std(travel) == 0:
        return False
    return abs(float(np.corrcoef(travel, along)[0, 1])) > MAX_MOTION_CORRELATION
