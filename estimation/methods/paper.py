"""The reference paper's method as written (Kim et al. 2018): the baseline every change is measured against.

Rectify, y-regulate and triangulate by DLT (sec. III-B), distance from the start in the PCA
plane (sec. III-C), a moving average, force by eq. 3 (sec. III-D), and downward crossings
of the mean (sec. III-E).
"""

from __future__ import annotations

import numpy as np

from ..displacement import first_principal_axis, plane_displacement
from ..force import paper_force
from ..geometry import rectify_stereo, regulate_y, triangulate_dlt, undistort_points
from ..io import TrialData
from ..kinematics import (
    TrackEstimate,
    joint_pixels,
    point_cloud,
    reprojection_rmse,
    require_stereo_frames,
    trajectories,
    usable_views,
)
from ..machine import Machine
from ..repetitions import count_repetitions
from ..smoothing import Track, moving_average_track
from .base import Method


def _triangulate(data: TrialData, pixels: np.ndarray) -> np.ndarray:
    """World points of every frame: rectified and y-regulated for a stereo pair, plain DLT for more views."""
    cameras = data.cameras
    if len(cameras) != 2:
        normalised = np.stack([undistort_points(c, pixels[v]) for v, c in enumerate(cameras)])
        return triangulate_dlt(np.stack([c.extrinsic for c in cameras]), normalised)
    rect = rectify_stereo(cameras[0], cameras[1])
    left = undistort_points(cameras[0], pixels[0], rotation=rect.rotation_left, projection=rect.projection_left)
    right = undistort_points(cameras[1], pixels[1], rotation=rect.rotation_right, projection=rect.projection_right)
    left, right = regulate_y(left, right)
    return triangulate_dlt(rect.projections_world(), np.stack([left, right]))


class PaperMethod(Method):
    name = "paper"

    def track(self, data: TrialData, window: tuple[float, float]) -> TrackEstimate:
        pixels, conf = joint_pixels(data, data.trial.joint)
        require_stereo_frames(data, pixels, conf)
        world = _triangulate(data, pixels)
        displacement = plane_displacement(world)
        track = moving_average_track(data.keypoints.times, displacement, window=window)
        centre, normal = first_principal_axis(world[np.all(np.isfinite(world), axis=1)])
        geometry = {
            "points_m": point_cloud(world),
            "plane": {"centre_m": centre.round(4).tolist(), "normal": normal.round(6).tolist()},
            "trajectories": trajectories(data.keypoints.times, {data.trial.joint: world}),
        }
        rms = reprojection_rmse(data.cameras, world, pixels, usable_views(pixels, conf))
        return TrackEstimate(track, np.isfinite(displacement), rms, geometry)

    def force(self, track: Track, *, machine: Machine, patient_mass_kg: float, weight_mass_kg: float) -> np.ndarray:
        return paper_force(
            track.acceleration_mps2, machine=machine, patient_mass_kg=patient_mass_kg, weight_mass_kg=weight_mass_kg
        )

    def count(self, track: Track) -> int:
        return count_repetitions(track.smoothed_m)
