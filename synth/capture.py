"""The capture: a stereo rig beside the machine, the body on the sled, and a pose estimator's keypoints.

Written for the generator alone (projection by ``cv2.projectPoints``, nothing from the estimator).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from .families import Family
from .physics import DURATION_S

JOINT_NAMES = (
    "hip_left",
    "hip_right",
    "knee_left",
    "knee_right",
    "ankle_left",
    "ankle_right",
    "shoulder_left",
    "shoulder_right",
)
SIZE = (1280, 720)


@dataclass(frozen=True)
class Lens:
    """One camera: intrinsics, Brown-Conrady distortion, and ``X_cam = rotation X_world + translation``."""

    name: str
    matrix: np.ndarray
    distortion: np.ndarray
    rotation: np.ndarray
    translation: np.ndarray

    def project(self, points: np.ndarray) -> np.ndarray:
        rvec, _ = cv2.Rodrigues(self.rotation)
        pixels, _ = cv2.projectPoints(np.asarray(points, float), rvec, self.translation, self.matrix, self.distortion)
        return pixels.reshape(-1, 2)


def _rotation(axis: int, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    i, j = [k for k in range(3) if k != axis]
    r = np.eye(3)
    r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
    return r


def rig(rng: np.random.Generator, family: Family) -> tuple[Lens, Lens]:
    """A ZED-like stereo pair at HD (120-mm baseline); the left camera is the world frame."""
    fx = 700.0 + rng.normal(0, 5)
    left = Lens(
        "left",
        np.array([[fx, 0, 640 + rng.normal(0, 4)], [0, fx, 360 + rng.normal(0, 4)], [0, 0, 1]]),
        np.array([-0.17, 0.028, 0.0004, -0.0002, 0.0]),
        np.eye(3),
        np.zeros(3),
    )
    rotation, _ = cv2.Rodrigues(rng.normal(0, family.rig_misalignment_rad, 3))
    lift = rng.uniform(*family.vertical_baseline_m) * rng.choice([-1.0, 1.0])
    centre = np.array([0.120, lift + rng.normal(0, 0.0003), rng.normal(0, 0.0005)])
    fx_r = fx + rng.normal(0, 2)
    right = Lens(
        "right",
        np.array([[fx_r, 0, 640 + rng.normal(0, 4)], [0, fx_r, 360 + rng.normal(0, 4)], [0, 0, 1]]),
        np.array([-0.168, 0.027, -0.0003, 0.0003, 0.0]),
        rotation,
        -rotation @ centre,
    )
    return left, right


def machine_frame(rng: np.random.Generator, family: Family) -> tuple[np.ndarray, np.ndarray]:
    """Rotation machine -> camera and the mid-hip start position in camera coordinates.

    Machine frame: X horizontal along the machine towards the foot plate, Y up, Z away from
    the camera. The camera looks at the machine's side, yawed, pitched down and rolled.
    """
    base = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, 1.0]])
    yaw = math.radians(rng.uniform(-14, 14))
    pitch = math.radians(rng.uniform(*family.pitch_deg))
    roll = math.radians(rng.uniform(*family.roll_deg) * rng.choice([-1.0, 1.0]))
    turn = _rotation(2, roll) @ _rotation(0, pitch) @ _rotation(1, yaw)
    hip_start = np.array([rng.uniform(-0.35, -0.15), rng.uniform(0.35, 0.55), rng.uniform(3.8, 4.2)])
    return turn @ base, hip_start


def frame_times(
    rng: np.random.Generator, family: Family, camera_hz: float, duration_s: float = DURATION_S
) -> np.ndarray:
    """Capture times of the frames that arrive (camera clock)."""
    mean = 1.0 / camera_hz
    count = int(duration_s * camera_hz * 1.5) + 10
    if family.periodic_frames:
        # A periodic clock with jitter; the encoder drops frames in bursts (4 % of bursts, 1-4 frames).
        times = rng.uniform(0.0, 0.1) + mean * np.arange(count) + rng.normal(0, 0.08 * mean, count)
        keep = np.ones(count, dtype=bool)
        for start in np.flatnonzero(rng.random(count) < 0.04):
            keep[start : start + rng.integers(1, 5)] = False
        times = np.sort(times[keep])
    else:
        shape = 8.0 if camera_hz < 15 else 40.0
        intervals = rng.gamma(shape, mean / shape, size=count)
        intervals[rng.random(count) < 0.03] *= 2.0
        times = rng.uniform(0.0, 0.1) + np.cumsum(intervals)
    return times[times < duration_s]


def lagged(t: np.ndarray, x: np.ndarray, lag_s: float) -> np.ndarray:
    """``x`` through a first-order lag of time constant ``lag_s`` (soft tissue following the seat)."""
    if lag_s <= 0:
        return x
    out = np.empty_like(x)
    out[0] = x[0]
    step = np.diff(t, prepend=t[0])
    alpha = 1.0 - np.exp(-step / lag_s)
    for k in range(1, x.size):
        out[k] = out[k - 1] + alpha[k] * (x[k] - out[k - 1])
    return out


@dataclass(frozen=True)
class Pose:
    """The body's fixed dimensions on the machine, and how its hips follow the sled."""

    rail: np.ndarray
    hip_start: np.ndarray
    to_camera: np.ndarray
    leg: str
    thigh_m: float
    shank_m: float
    hip_gain: float
    pelvic_tilt_rad: float
    #: The resting foot stands on the floor (still) instead of riding with the seat.
    resting_foot_on_floor: bool = False


def body(x_hip: np.ndarray, flexion: np.ndarray, pose: Pose, *, hyperextends: bool) -> tuple[dict, np.ndarray]:
    """3-D joints (camera frame) for the hips' travel ``x_hip`` along the rail; the working foot is on the plate.

    The pelvis tilts back by ``pelvic_tilt_rad`` over the range (``flexion`` 1 -> 0), which
    moves each hip joint centre about the sacrum, 9 cm behind and 5 cm below it.
    """
    thigh_m, shank_m = pose.thigh_m, pose.shank_m
    hip_mid = pose.hip_start + np.outer(x_hip, pose.rail)
    lateral = pose.to_camera[:, 2] / np.linalg.norm(pose.to_camera[:, 2])
    up = pose.to_camera @ np.array([0.0, 1.0, 0.0])
    towards_plate = -pose.rail
    lever = 0.09 * towards_plate - 0.05 * up
    tilt = pose.pelvic_tilt_rad * (1.0 - flexion)
    hip_mid = hip_mid + np.outer(np.cos(tilt) - 1.0, lever) + np.outer(np.sin(tilt), np.cross(lateral, lever))
    rest = math.hypot(thigh_m, shank_m)
    in_plane = np.cross(lateral, towards_plate)
    ankle_dir = math.cos(math.radians(45.0)) * towards_plate + math.sin(math.radians(45.0)) * in_plane * np.sign(
        in_plane @ up
    )
    joints, hyperextended = {}, np.zeros(x_hip.size, dtype=bool)
    for side, sign in (("left", -1.0), ("right", 1.0)):
        offset = sign * 0.09 * lateral
        hip = hip_mid + offset
        if side == pose.leg:
            ankle = np.broadcast_to(pose.hip_start + offset + rest * ankle_dir, hip.shape).copy()
        else:
            # Where the seat carries it at the start of the travel; on the floor it stays there.
            tucked = 0.55 * (thigh_m + shank_m) * (0.8 * towards_plate - 0.6 * up)
            if pose.resting_foot_on_floor:
                ankle = np.broadcast_to(pose.hip_start + offset + tucked, hip.shape).copy()
            else:
                ankle = hip + tucked
        span = ankle - hip
        dist = np.linalg.norm(span, axis=1, keepdims=True)
        reach = np.clip(dist, 1e-6, thigh_m + shank_m - 1e-4)
        along = (thigh_m**2 - shank_m**2 + reach**2) / (2 * reach)
        height = np.sqrt(np.clip(thigh_m**2 - along**2, 0.0, None))
        bend = np.cross(span / dist, lateral)
        bend *= np.sign(np.sum(bend * up, axis=1, keepdims=True) + 1e-12)
        if hyperextends and side == pose.leg:
            hyperextended = dist[:, 0] > 0.985 * (thigh_m + shank_m)
            height[hyperextended] = -0.02
        joints[f"hip_{side}"] = hip
        joints[f"knee_{side}"] = hip + span / dist * along + bend * height
        joints[f"ankle_{side}"] = ankle
        joints[f"shoulder_{side}"] = hip - 0.5 * towards_plate + 0.25 * up + 0.08 * offset
    return joints, hyperextended


def _drift(rng: np.random.Generator, times: np.ndarray, family: Family) -> np.ndarray:
    """A view's keypoint bias over time (pixels): an Ornstein-Uhlenbeck process.

    ``tuning``: 1.5 px, correlated from frame to frame (0.8 per frame); ``held_out``: 2.5 px that
    wanders over seconds (time constant 4 s), the bias of a detector that locks onto clothing.
    """
    n = times.size
    step = np.diff(times, prepend=times[0])
    if family.correlated_jitter:
        sigma, keep = 2.5, np.exp(-step / 4.0)
    else:
        sigma, keep = 1.5, np.full(n, 0.8)
    drift = np.zeros((n, 2))
    drift[0] = rng.normal(0, sigma, 2) if family.correlated_jitter else 0.0
    for k in range(1, n):
        drift[k] = keep[k] * drift[k - 1] + rng.normal(0, sigma * math.sqrt(1 - keep[k] ** 2), 2)
    return drift


def _jitter(rng: np.random.Generator, n: int, sigma: float, common: np.ndarray | None) -> np.ndarray:
    """Per-frame pixel noise; with ``common``, half its variance is shared by every joint of the view."""
    if common is None:
        return rng.normal(0, sigma, (n, 2))
    own = rng.normal(0, sigma, (n, 2)) @ np.array([[1.0, 0.4], [0.0, 0.92]])
    return math.sqrt(0.5) * own + math.sqrt(0.5) * sigma * common


def observe(
    rng: np.random.Generator,
    family: Family,
    cameras: tuple[Lens, Lens],
    joints: dict[str, np.ndarray],
    near_side: str,
    flexion: np.ndarray,
    thigh_dir: dict[str, np.ndarray],
    lost_track: tuple[float, float] | None,
    times: np.ndarray,
) -> dict[str, np.ndarray]:
    """Pose-estimator output per view: ``(n, len(JOINT_NAMES), 3)`` of x, y, confidence (nan where missed)."""
    n = times.size
    out = {}
    slide = rng.normal(0.0, 0.008)  # metres the hip keypoint slides along the thigh per unit flexion
    for view_number, cam in enumerate(cameras):
        arr = np.full((n, len(JOINT_NAMES), 3), np.nan)
        y_offset = rng.normal(0.0, 1.5)
        drift = _drift(rng, times, family)
        common = rng.normal(0, 1.0, (n, 2)) if family.correlated_jitter else None
        for j, name in enumerate(JOINT_NAMES):
            points = joints[name]
            if name.startswith("hip"):
                points = points + slide * flexion[:, None] * thigh_dir[name.split("_")[1]]
            far = not name.endswith(near_side)
            pix = cam.project(points) + _jitter(rng, n, 2.0 * (1.4 if far else 1.0), common) + drift
            pix[:, 1] += y_offset
            conf = np.clip(rng.normal(0.82 if not far else 0.62, 0.08, n), 0.05, 0.99)
            outlier = rng.random(n) < (0.008 if not far else 0.015)
            angle = rng.uniform(0, 2 * math.pi, n)
            jump = rng.uniform(8, 30, n)
            pix[outlier] += np.column_stack([np.cos(angle), np.sin(angle)])[outlier] * jump[outlier, None]
            conf[outlier] = rng.uniform(0.25, 0.7, outlier.sum())
            if lost_track is not None and view_number == 0:
                lost = (times >= lost_track[0]) & (times <= lost_track[1])
                pix[lost] += rng.uniform(20, 40) * np.array([1.0, 0.3])
                conf[lost] = rng.uniform(0.45, 0.75, lost.sum())
            missing = rng.random(n) < (0.04 if not far else 0.08)
            pix[missing] = np.nan
            conf[missing] = np.nan
            arr[:, j, :2] = pix
            arr[:, j, 2] = conf
        out[cam.name] = arr
    return out
