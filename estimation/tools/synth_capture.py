"""The synthetic cohort's capture: the stereo rig, the body on the machine, and the pose estimator's keypoints.

The rig is a ZED-like pair (HD, 120 mm baseline) about 4 m from the machine; the body's
joints follow the sled with a hip that slides with flexion; the keypoints carry per-view
jitter, slow bias, gross mis-detections, missed frames and lost tracks, with confidences
that only loosely follow the error.
"""

from __future__ import annotations

import math

import numpy as np

from ..geometry import project_points
from ..io import JOINTS, Camera
from .synth_motion import DURATION_S


def rig(rng: np.random.Generator) -> tuple[Camera, Camera]:
    """A ZED-like stereo pair at HD: left camera is the world frame."""
    size = (1280, 720)
    fx = 700.0 + rng.normal(0, 5)
    left = Camera(
        "left",
        np.array([[fx, 0, 640 + rng.normal(0, 4)], [0, fx, 360 + rng.normal(0, 4)], [0, 0, 1]]),
        np.array([-0.17, 0.028, 0.0004, -0.0002, 0.0]),
        np.eye(3),
        np.zeros(3),
        size,
    )
    rvec = rng.normal(0, 0.002, 3)
    import cv2  # noqa: PLC0415 - only the generator builds rotations from vectors

    rotation, _ = cv2.Rodrigues(rvec)
    centre = np.array([0.120, rng.normal(0, 0.0003), rng.normal(0, 0.0005)])
    fx_r = fx + rng.normal(0, 2)
    right = Camera(
        "right",
        np.array([[fx_r, 0, 640 + rng.normal(0, 4)], [0, fx_r, 360 + rng.normal(0, 4)], [0, 0, 1]]),
        np.array([-0.168, 0.027, -0.0003, 0.0003, 0.0]),
        rotation,
        -rotation @ centre,
        size,
    )
    return left, right


def machine_frame(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Rotation machine->camera and the mid-hip start position in camera coordinates.

    Machine frame: X horizontal along the machine towards the foot plate, Y up, Z away
    from the camera. The camera looks at the machine's side, yawed and pitched a little.
    """
    base = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, 1.0]])
    yaw, pitch = math.radians(rng.uniform(-14, 14)), math.radians(rng.uniform(6, 14))
    r_yaw = np.array([[math.cos(yaw), 0, math.sin(yaw)], [0, 1, 0], [-math.sin(yaw), 0, math.cos(yaw)]])
    r_pitch = np.array([[1, 0, 0], [0, math.cos(pitch), -math.sin(pitch)], [0, math.sin(pitch), math.cos(pitch)]])
    hip_start = np.array([rng.uniform(-0.35, -0.15), rng.uniform(0.35, 0.55), rng.uniform(3.8, 4.2)])
    return r_pitch @ r_yaw @ base, hip_start


def frame_times(rng: np.random.Generator, camera_hz: float) -> np.ndarray:
    mean = 1.0 / camera_hz
    shape = 8.0 if camera_hz < 15 else 40.0
    intervals = rng.gamma(shape, mean / shape, size=int(DURATION_S * camera_hz * 1.5) + 10)
    drop = rng.random(intervals.size) < 0.03
    intervals[drop] *= 2.0
    times = rng.uniform(0.0, 0.1) + np.cumsum(intervals)
    return times[times < DURATION_S]


def body(
    x: np.ndarray,
    *,
    rail: np.ndarray,
    hip_start: np.ndarray,
    to_camera: np.ndarray,
    leg: str,
    thigh_m: float,
    shank_m: float,
    hyperextends: bool,
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """3-D joint positions (camera frame) for sled displacements ``x``; the working leg's foot is on the plate.

    Returns the joints and, per frame, whether the working knee is hyper-extended (a
    patient who ``hyperextends`` does so once the leg is within 1.5 % of straight).
    """
    hip_mid = hip_start + np.outer(x, rail)
    lateral = to_camera[:, 2]  # machine Z (away from the camera) in camera coordinates
    up = to_camera @ np.array([0.0, 1.0, 0.0])
    rest = math.hypot(thigh_m, shank_m)
    towards_plate = -rail
    # Ankle on the plate: 45 degrees off the rail, in the sagittal plane, at 90-degree knee.
    sagittal_normal = lateral / np.linalg.norm(lateral)
    tilt = math.radians(45.0)
    in_plane = np.cross(sagittal_normal, towards_plate)
    ankle_dir = math.cos(tilt) * towards_plate + math.sin(tilt) * in_plane * np.sign(in_plane @ up)
    joints = {}
    hyperextended = np.zeros(x.size, dtype=bool)
    for side, sign in (("left", -1.0), ("right", 1.0)):
        offset = sign * 0.09 * sagittal_normal
        hip = hip_mid + offset
        if side == leg:
            ankle = hip_start + offset + rest * ankle_dir
        else:
            ankle = hip + 0.55 * (thigh_m + shank_m) * (0.8 * towards_plate - 0.6 * up)
        span = ankle - hip
        dist = np.linalg.norm(span, axis=1, keepdims=True)
        reach = np.clip(dist, 1e-6, thigh_m + shank_m - 1e-4)
        along = (thigh_m**2 - shank_m**2 + reach**2) / (2 * reach)
        height = np.sqrt(np.clip(thigh_m**2 - along**2, 0.0, None))
        bend = np.cross(span / dist, sagittal_normal)
        bend *= np.sign(np.sum(bend * up, axis=1, keepdims=True) + 1e-12)
        if hyperextends and side == leg:
            hyperextended = dist[:, 0] > 0.985 * (thigh_m + shank_m)
            height[hyperextended] = -0.02
        knee = hip + span / dist * along + bend * height
        joints[f"hip_{side}"] = hip
        joints[f"knee_{side}"] = knee
        joints[f"ankle_{side}"] = ankle
        joints[f"shoulder_{side}"] = hip - 0.5 * towards_plate + 0.25 * up + 0.08 * offset
    return joints, hyperextended


def observe(
    rng: np.random.Generator,
    cameras: tuple[Camera, Camera],
    joints: dict[str, np.ndarray],
    near_side: str,
    flexion: np.ndarray,
    thigh_dir: dict[str, np.ndarray],
    lost_track: tuple[float, float] | None,
    times: np.ndarray,
) -> dict[str, np.ndarray]:
    """Pose-estimator output per view: ``(n, len(JOINTS), 3)`` of x, y, confidence."""
    n = times.size
    out = {}
    slide = rng.normal(0.0, 0.008)  # metres the hip keypoint slides along the thigh per unit flexion
    for view_number, cam in enumerate(cameras):
        arr = np.full((n, len(JOINTS), 3), np.nan)
        y_offset = rng.normal(0.0, 1.5)
        drift = np.zeros((n, 2))
        for k in range(1, n):
            drift[k] = 0.8 * drift[k - 1] + rng.normal(0, 1.5 * math.sqrt(1 - 0.8**2), 2)
        for j, name in enumerate(JOINTS):
            points = joints[name]
            if name.startswith("hip"):
                points = points + slide * flexion[:, None] * thigh_dir[name.split("_")[1]]
            pix = project_points(cam, points)
            far = not name.endswith(near_side)
            sigma = 2.0 * (1.4 if far else 1.0)
            pix = pix + rng.normal(0, sigma, (n, 2)) + drift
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
