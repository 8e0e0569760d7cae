"""What both methods share: the trial's window, a joint's pixels, the knee angle and the result's 3-D cloud."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import InputError
from .geometry import project_points, undistort_points
from .io import JOINT_INDEX, Camera, TrialData
from .rail_depth import RailDepth
from .smoothing import Track

MIN_FRAMES = 8
#: A stretch of the window longer than this (s) without a frame in the track is reported as a gap: a
#: push rises in 0.5-1 s, so across a second the smoother's curve is a guess, not a reading. Shorter
#: ones are routine at 8 Hz: on the held-out 505-test cohort the stretches over 0.5 s had a median of
#: 0.62 s (bursts of dropped frames), and 11 % of trials held one over a second.
MIN_GAP_S = 1.0


@dataclass(frozen=True)
class TrackEstimate:
    """One method's camera-only track of the sled, before the trial's bookkeeping is added."""

    track: Track
    #: Frames whose position entered the track.
    used: np.ndarray
    reprojection_rmse_px: float | None
    #: The joint's 3-D cloud and the fitted PCA plane (paper) or rail line (default), for the trial page.
    geometry: dict[str, Any] | None
    #: RMS (px) of the image motion the views shared, where it was taken out of the keypoints.
    shared_motion_px: float | None = None
    #: The hips' rail depth and its standard error (:mod:`estimation.rail_depth`), where it was read.
    rail_depth: RailDepth | None = None
    #: The still joints the shared motion was read off, where it was taken out.
    still_joints: tuple[str, ...] = ()
    #: Frames of a view whose left and right labels were swapped back (:mod:`estimation.side_swaps`).
    mirrored_frames: int = 0


@dataclass(frozen=True)
class Kinematics:
    """A trial's camera-only estimate of the sled's motion."""

    method: str
    track: Track
    frames: int
    frames_used: int
    reprojection_rmse_px: float | None
    knee_angle_deg: np.ndarray | None
    frame_times: np.ndarray
    geometry: dict[str, Any] | None = None
    shared_motion_px: float | None = None
    shared_motion_joints: tuple[str, ...] = ()
    mirrored_frames: int = 0
    rail_depth: RailDepth | None = None
    #: Stretches of the window (s) longer than :data:`MIN_GAP_S` without a frame in the track.
    frame_gaps_s: tuple[tuple[float, float], ...] = ()


def trial_window(data: TrialData) -> tuple[float, float]:
    """The window of interest (trial.json's ``window_s``, within the recording), with enough frames."""
    times = data.keypoints.times
    start, end = float(times[0]), float(times[-1])
    if data.trial.window_s is not None:
        start, end = max(start, data.trial.window_s[0]), min(end, data.trial.window_s[1])
    inside = int(np.sum((times >= start) & (times <= end)))
    if end <= start or inside < MIN_FRAMES:
        raise InputError(
            f"holds {inside} camera frames; at least {MIN_FRAMES} are needed", file="trial.json", field="window_s"
        )
    return start, end


def frame_gaps(
    times: np.ndarray, used: np.ndarray, window: tuple[float, float], *, min_gap_s: float = MIN_GAP_S
) -> tuple[tuple[float, float], ...]:
    """Stretches of ``window`` longer than ``min_gap_s`` with no used frame, from the window's start to its end.

    Parameters
    ----------
    times : ndarray, shape (n,)
        Frame times (s), increasing.
    used : ndarray of bool, shape (n,)
        The frames whose position entered the track.
    window : (start, end)
        The window of interest.
    """
    inside = np.asarray(times)[np.asarray(used) & (times >= window[0]) & (times <= window[1])]
    edges = np.concatenate([[window[0]], inside, [window[1]]])
    long = np.flatnonzero(np.diff(edges) > min_gap_s)
    return tuple((float(edges[k]), float(edges[k + 1])) for k in long)


def joint_pixels(data: TrialData, joint: str) -> tuple[np.ndarray, np.ndarray]:
    """Pixels ``(n_views, n, 2)`` and confidence ``(n_views, n)`` of a joint, ``hip_mid`` the hips' midpoint."""
    pixels, conf = [], []
    for cam in data.cameras:
        view = data.keypoints.views[cam.name]
        if joint == "hip_mid":
            left, right = view[:, JOINT_INDEX["hip_left"]], view[:, JOINT_INDEX["hip_right"]]
            pixels.append(0.5 * (left[:, :2] + right[:, :2]))
            conf.append(np.fmin(left[:, 2], right[:, 2]) * (np.isfinite(left[:, 2]) & np.isfinite(right[:, 2])))
        else:
            point = view[:, JOINT_INDEX[joint]]
            pixels.append(point[:, :2])
            conf.append(point[:, 2])
    return np.asarray(pixels), np.nan_to_num(np.asarray(conf), nan=0.0)


def usable_views(pixels: np.ndarray, conf: np.ndarray) -> np.ndarray:
    """``(n_views, n)``: where a view saw the joint."""
    return np.all(np.isfinite(pixels), axis=2) & (conf > 0)


def stereo_frames(pixels: np.ndarray, conf: np.ndarray) -> int:
    """How many frames at least two views saw."""
    return int(np.sum(usable_views(pixels, conf).sum(axis=0) >= 2))


def require_stereo_frames(data: TrialData, pixels: np.ndarray, conf: np.ndarray) -> int:
    """Frames seen by two views; an error naming the joint when there are too few."""
    count = stereo_frames(pixels, conf)
    if count < MIN_FRAMES:
        raise too_few_frames(data, count)
    return count


def too_few_frames(data: TrialData, count: int) -> InputError:
    return InputError(
        f"the joint {data.trial.joint} is seen by two views in {count} frames; at least {MIN_FRAMES} are needed",
        file=data.trial.keypoints if isinstance(data.trial.keypoints, str) else "keypoints",
        field="joint",
    )


def reprojection_rmse(cameras: list[Camera], world: np.ndarray, pixels: np.ndarray, usable: np.ndarray) -> float | None:
    """RMS pixel distance between the observations and their triangulated points, reprojected."""
    errors = []
    for v, cam in enumerate(cameras):
        ok = usable[v] & np.all(np.isfinite(world), axis=1)
        if ok.any():
            errors.append(np.sum((project_points(cam, world[ok]) - pixels[v, ok]) ** 2, axis=1))
    if not errors:
        return None
    return float(np.sqrt(np.mean(np.concatenate(errors))))


def knee_angles(data: TrialData) -> np.ndarray | None:
    """Knee angle of the trial's leg in the first view (degrees; above 180 is hyper-extension).

    The camera looks at the machine from the side, so the sagittal plane is close to the
    image plane and the 2-D angle needs no depth (which a stereo pair 4 m away resolves
    poorly). The sign is fixed by the flexed start of the trial.
    """
    view = data.keypoints.views[data.cameras[0].name]
    leg = data.trial.leg
    pts = [undistort_points(data.cameras[0], view[:, JOINT_INDEX[f"{j}_{leg}"], :2]) for j in ("hip", "knee", "ankle")]
    hip, knee, ankle = pts
    thigh, shank = hip - knee, ankle - knee
    cross = thigh[:, 0] * shank[:, 1] - thigh[:, 1] * shank[:, 0]
    dot = np.sum(thigh * shank, axis=1)
    interior = np.degrees(np.abs(np.arctan2(cross, dot)))
    ok = np.isfinite(interior)
    if ok.sum() < MIN_FRAMES:
        return None
    first = np.flatnonzero(ok)[:MIN_FRAMES]
    reference = np.sign(np.median(cross[first]))
    return np.where(np.sign(cross) == reference, interior, 360.0 - interior)


def trajectories(times: np.ndarray, joints: dict[str, np.ndarray]) -> dict[str, list]:
    """Each joint's triangulated point at every frame, rounded to 0.1 mm, ``None`` where it is missing.

    The result document's ``geometry.trajectories``: what the C3D export writes as points.
    """
    block: dict[str, list] = {"time_s": np.round(np.asarray(times, dtype=float), 4).tolist()}
    for name, points in joints.items():
        finite = np.all(np.isfinite(points), axis=1)
        block[name] = [p if ok else None for p, ok in zip(np.round(points, 4).tolist(), finite, strict=True)]
    return block


def point_cloud(points: np.ndarray, limit: int = 400) -> list[list[float]]:
    """At most ``limit`` finite points, evenly taken, rounded to 0.1 mm (for the result document)."""
    finite = points[np.all(np.isfinite(points), axis=1)]
    step = max(1, int(np.ceil(finite.shape[0] / limit)))
    return np.round(finite[::step], 4).tolist()
