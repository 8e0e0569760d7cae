"""Sled displacement from a joint's 3-D track.

Two estimators:

* :func:`plane_displacement` - the reference paper's (Kim et al. 2018, sec. III-C): PCA of
  the hip point cloud, projection onto the plane of the 2nd and 3rd principal components
  (the 1st being the depth-error direction), Euclidean distance from the first position.
* :func:`rail_displacement` - the project's: the sled runs on a straight rail, so the hip
  moves on a line. The line is fitted robustly in the plane square to the viewing ray
  (where triangulation noise is small and isotropic), and each frame's position on it is
  solved from the raw image observations by Gauss-Newton with Tukey-biweight
  reweighting (Hampel et al., *Robust Statistics*, 1986). One coordinate per frame is
  observed by every view, so depth error no longer enters, single-view frames still
  count, and mis-detections are voted down by the other views.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .geometry import project_points
from .io.calibration import Camera
from .rail_orientation import points_backwards, stereo_points
from .robust import RAYLEIGH_MEDIAN, tukey_weights


def plane_displacement(points: np.ndarray) -> np.ndarray:
    """The paper's displacement: distance from the start within the PCA plane.

    Parameters
    ----------
    points : ndarray, shape (n, 3)
        3-D joint positions; ``nan`` rows (frames without a stereo pair) are skipped.

    Returns
    -------
    ndarray, shape (n,)
        Euclidean distance of each projected point from the first valid projected point;
        ``nan`` where the input is ``nan``.
    """
    points = np.asarray(points, dtype=float)
    ok = np.all(np.isfinite(points), axis=1)
    out = np.full(points.shape[0], np.nan)
    if ok.sum() < 3:
        return out
    cloud = points[ok]
    centre, first = first_principal_axis(cloud)
    projected = cloud - np.outer((cloud - centre) @ first, first)
    out[ok] = np.linalg.norm(projected - projected[0], axis=1)
    return out


def first_principal_axis(cloud: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centroid and first principal component of a point cloud (the paper's depth-error direction)."""
    centre = cloud.mean(axis=0)
    _, _, vh = np.linalg.svd(cloud - centre, full_matrices=False)
    return centre, vh[0]


@dataclass(frozen=True)
class RailFit:
    """A joint's track reduced to a position on a straight line.

    Attributes
    ----------
    position : ndarray, shape (n,)
        Signed position along ``direction`` (metres), ``nan`` for frames without any inlier view.
    information : ndarray, shape (n,)
        Fisher information of each position (1 / variance, in 1/m^2 per px^-2): the smoother's weights.
    origin, direction : ndarray, shape (3,)
        The fitted line (world frame); ``direction`` has unit length and points the way the legs extend.
    inliers : ndarray of bool, shape (n_views, n)
        Observations kept by the robust reweighting.
    residual_px : ndarray, shape (n_views, n)
        Reprojection residual of each observation on the fitted line, in pixels.
    points : ndarray, shape (n, 3)
        The weighted-DLT triangulation of each frame (world frame; ``nan`` without two views).
    """

    position: np.ndarray
    information: np.ndarray
    origin: np.ndarray
    direction: np.ndarray
    inliers: np.ndarray
    residual_px: np.ndarray
    points: np.ndarray

    def position_along(self, direction: np.ndarray) -> np.ndarray:
        """``position`` signed along ``direction``: two fits of one rail may point either way."""
        return self.position if self.direction @ direction >= 0 else -self.position

    def pixel_residuals(self, cameras: list[Camera], pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each inlier observation less the fitted point's projection, and the image direction square to the rail.

        Parameters
        ----------
        cameras : list of Camera
            The views the fit was made from, in its order.
        pixels : ndarray, shape (n_views, n, 2)
            The raw pixels the fit was made from.

        Returns
        -------
        residual, across : ndarray, shape (n_views, n, 2)
            ``nan`` for outliers, missed observations and frames without a position; ``across`` is
            the unit normal of the rail's projection at the fitted point.
        """
        world = self.origin + np.outer(self.position, self.direction)
        residual, across = np.full(pixels.shape, np.nan), np.full(pixels.shape, np.nan)
        for view, camera in enumerate(cameras):
            predicted = project_points(camera, world)
            ahead = project_points(camera, world + 0.01 * self.direction) - predicted
            length = np.linalg.norm(ahead, axis=1, keepdims=True)
            with np.errstate(invalid="ignore", divide="ignore"):
                across[view] = np.column_stack([-ahead[:, 1], ahead[:, 0]]) / length
            residual[view] = np.where(self.inliers[view][:, None], pixels[view] - predicted, np.nan)
        return residual, across


def _robust_line(whitened: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Line through points by PCA, twice trimming points beyond 3.5 robust sigmas.

    With isotropic noise across the line (here: the lateral plane of the camera) the
    off-line distance of a good point is Rayleigh distributed, whose median is 1.1774 sigma.
    """
    keep = np.ones(len(whitened), dtype=bool)
    for _ in range(3):
        centre = whitened[keep].mean(axis=0)
        _, _, vh = np.linalg.svd(whitened[keep] - centre, full_matrices=False)
        axis = vh[0]
        offset = whitened - centre
        distance = np.linalg.norm(offset - np.outer(offset @ axis, axis), axis=1)
        sigma = np.median(distance[keep]) / RAYLEIGH_MEDIAN + 1e-12
        keep = distance < 3.5 * sigma
    return centre, axis


def _line_through(cameras: list[Camera], world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Origin and direction of the trial's rail line, square to the mean viewing ray.

    One 35-s trial cannot resolve how far the rail runs towards the camera (one pixel of
    disparity is about 0.2 m of depth at 4 m with a 12-cm baseline: fitting that slope
    per trial cost 2-6 % of displacement accuracy on the synthetic cohort), so the line
    is taken in the plane square to the mean viewing ray, the camera being mounted
    beside the machine; a rail yawed by 10 degrees then reads 1.5 % short.
    """
    mean_centre = np.mean([c.centre for c in cameras], axis=0)
    middle = np.median(world, axis=0)
    ray = (middle - mean_centre) / np.linalg.norm(middle - mean_centre)
    flat = world - np.outer((world - middle) @ ray, ray)
    centre, axis = _robust_line(flat)
    direction = axis - (axis @ ray) * ray
    return centre, direction / np.linalg.norm(direction)


def rail_displacement(
    cameras: list[Camera],
    normalised: np.ndarray,
    confidence: np.ndarray,
    *,
    iterations: int = 6,
    min_scale_px: float = 0.5,
    extends_from: np.ndarray | None = None,
) -> RailFit:
    """Fit the rail line and each frame's position on it from raw observations.

    Parameters
    ----------
    cameras : list of Camera
        The calibrated views, in the order of ``normalised``.
    normalised : ndarray, shape (n_views, n, 2)
        Undistorted normalised image coordinates of the joint; ``nan`` where missing.
    confidence : ndarray, shape (n_views, n)
        Detector confidence in [0, 1], the observations' prior weights.
    iterations : int
        Gauss-Newton / reweighting rounds.
    min_scale_px : float
        Floor of the robust residual scale, so that near-perfect data does not reject
        good observations.
    extends_from : ndarray, shape (3,), optional
        A world point that the joint moves away from as the legs extend: the working foot on its
        plate (:func:`~estimation.rail_orientation.still_point`). The line then points away from
        it (positions rise as the legs extend: the contract's sign). Without it the positions are
        taken to rise from the recording's start (:mod:`estimation.rail_orientation`).

    Returns
    -------
    RailFit

    Raises
    ------
    ValueError
        Fewer than 3 frames seen by two views (no line can be fitted).
    """
    n_views, n = normalised.shape[:2]
    valid = np.all(np.isfinite(normalised), axis=2) & (confidence > 0)
    conf = np.where(valid, confidence, 0.0)
    # Work in the first camera's frame: the DLT and the medians are not invariant to the
    # calibration's choice of world frame, the first camera is part of the rig.
    world_to_first = (cameras[0].rotation, cameras[0].translation)
    cameras = [_in_frame(c, *world_to_first) for c in cameras]
    world = stereo_points(cameras, normalised, confidence)
    stereo = np.all(np.isfinite(world), axis=1)
    if stereo.sum() < 3:
        raise ValueError("fewer than 3 frames are seen by two views")
    origin, direction = _line_through(cameras, world[stereo])
    position = np.zeros(n)
    position[stereo] = (world[stereo] - origin) @ direction
    focal = np.array([[c.matrix[0, 0], c.matrix[1, 1]] for c in cameras])
    weights = conf.copy()
    residual = np.full((n_views, n), np.nan)
    information = np.zeros(n)
    obs = np.where(valid[..., None], normalised, 0.0)
    for round_number in range(iterations):
        gradient = np.zeros(n)
        hessian = np.zeros(n)
        for v, cam in enumerate(cameras):
            xc = (origin + np.outer(position, direction)) @ cam.rotation.T + cam.translation
            dc = cam.rotation @ direction
            proj = xc[:, :2] / xc[:, 2:3]
            res = (proj - obs[v]) * focal[v]
            jac = (dc[:2] - proj * dc[2]) / xc[:, 2:3] * focal[v]
            residual[v] = np.where(valid[v], np.linalg.norm(res, axis=1), np.nan)
            gradient += weights[v] * np.sum(jac * res, axis=1)
            hessian += weights[v] * np.sum(jac * jac, axis=1)
        seen = hessian > 0
        position[seen] -= gradient[seen] / hessian[seen]
        information = hessian
        if round_number >= 1:
            scale = max(float(np.nanmedian(residual[valid])) / RAYLEIGH_MEDIAN, min_scale_px)
            weights = conf * tukey_weights(np.nan_to_num(residual, nan=np.inf) / scale)
    inliers = weights > 0
    position[information <= 0] = np.nan
    if points_backwards(position, np.median(world[stereo], axis=0), direction, extends_from, world_to_first):
        direction, position = -direction, -position
    rotation, translation = world_to_first
    origin, direction = rotation.T @ (origin - translation), rotation.T @ direction
    points = (world - translation) @ rotation
    return RailFit(position, information, origin, direction, inliers, residual, points)


def _in_frame(camera: Camera, rotation: np.ndarray, translation: np.ndarray) -> Camera:
    """``camera`` re-expressed in the frame ``X' = rotation X + translation``."""
    new_rotation = camera.rotation @ rotation.T
    return replace(camera, rotation=new_rotation, translation=camera.translation - new_rotation @ translation)


def merge_rail_fits(fits: list[RailFit]) -> tuple[np.ndarray, np.ndarray]:
    """One position track from several keypoints that ride the sled (e.g. both hips).

    Each fit's positions are oriented along the first fit's direction and shifted so that
    their median difference from the first fit's is zero (each line has its own origin),
    then every frame averages the fits weighted by their information, and the informations add.

    Returns
    -------
    position, information : ndarray, shape (n,)
    """
    reference = fits[0].position
    shifted, weights = [], []
    for fit in fits:
        # Every keypoint rides the same rail: one direction for all.
        position = fit.position_along(fits[0].direction)
        offset = np.nanmedian(position - reference) if fit is not fits[0] else 0.0
        position = position - (offset if np.isfinite(offset) else 0.0)
        usable = np.isfinite(position) & (fit.information > 0)
        shifted.append(np.where(usable, position, 0.0))
        weights.append(np.where(usable, fit.information, 0.0))
    weight = np.sum(weights, axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        position = np.sum(np.multiply(shifted, weights), axis=0) / weight
    position[weight <= 0] = np.nan
    return position, weight
