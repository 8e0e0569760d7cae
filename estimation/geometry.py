"""Multi-view geometry: undistortion, stereo rectification, y-regulation, DLT triangulation.

References
----------
R. Szeliski, *Computer Vision: Algorithms and Applications*, 2011 (the reference paper's
[22]): ch. 6 reprojection error, ch. 7 linear (DLT) triangulation, ch. 11 rectification.
R. Hartley and A. Zisserman, *Multiple View Geometry*, 2nd ed., 2004, sec. 12.2 (the
homogeneous least-squares DLT used here).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .io.calibration import Camera

_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 1e-9)


def undistort_points(
    camera: Camera, pixels: np.ndarray, *, rotation: np.ndarray | None = None, projection: np.ndarray | None = None
) -> np.ndarray:
    """Raw (distorted) pixels to normalised image coordinates, or to rectified pixels.

    Wraps ``cv2.undistortPoints`` with 20 iterations to convergence (its default of 5
    leaves visible error towards the image corners).

    Parameters
    ----------
    camera : Camera
    pixels : ndarray, shape (n, 2)
        ``nan`` rows stay ``nan``.
    rotation, projection : ndarray, optional
        A rectifying rotation and projection (``R1, P1`` of ``cv2.stereoRectify``): the
        output is then in rectified pixels.
    """
    pixels = np.asarray(pixels, dtype=float).reshape(-1, 2)
    out = np.full_like(pixels, np.nan)
    ok = np.all(np.isfinite(pixels), axis=1)
    if ok.any():
        out[ok] = cv2.undistortPoints(
            pixels[ok].reshape(-1, 1, 2),
            camera.matrix,
            camera.distortion,
            None,
            rotation,
            projection,
            _UNDISTORT_CRITERIA,
        ).reshape(-1, 2)
    return out


def project_points(camera: Camera, world: np.ndarray) -> np.ndarray:
    """World points to raw (distorted) pixel coordinates of ``camera``.

    Parameters
    ----------
    world : ndarray, shape (n, 3)
        ``nan`` rows give ``nan`` pixels.
    """
    world = np.asarray(world, dtype=float).reshape(-1, 3)
    out = np.full((world.shape[0], 2), np.nan)
    ok = np.all(np.isfinite(world), axis=1)
    if ok.any():
        rvec, _ = cv2.Rodrigues(camera.rotation)
        projected, _ = cv2.projectPoints(world[ok], rvec, camera.translation, camera.matrix, camera.distortion)
        out[ok] = projected.reshape(-1, 2)
    return out


@dataclass(frozen=True)
class Rectification:
    """A rectified stereo pair: per-camera rectifying rotations and new projection matrices."""

    rotation_left: np.ndarray
    rotation_right: np.ndarray
    projection_left: np.ndarray
    projection_right: np.ndarray
    world_to_left: np.ndarray

    def projections_world(self) -> np.ndarray:
        """Both rectified 3x4 projection matrices acting on world coordinates.

        ``P1`` and ``P2`` of ``cv2.stereoRectify`` act on the rectified first camera's frame,
        which is the first camera's frame turned by ``R1``: world -> first camera -> ``R1`` -> ``P``.
        """
        rectified = np.eye(4)
        rectified[:3, :3] = self.rotation_left
        to_rectified = rectified @ self.world_to_left
        return np.stack([self.projection_left @ to_rectified, self.projection_right @ to_rectified])


def rectify_stereo(left: Camera, right: Camera) -> Rectification:
    """Rectify a stereo pair with OpenCV's Bouguet method (``cv2.stereoRectify``).

    The rectified projections are expressed on world coordinates, so points
    triangulated from rectified coordinates land in the world frame of the calibration.
    """
    relative_r = right.rotation @ left.rotation.T
    relative_t = right.translation - relative_r @ left.translation
    r1, r2, p1, p2, *_ = cv2.stereoRectify(
        left.matrix,
        left.distortion,
        right.matrix,
        right.distortion,
        left.size,
        relative_r,
        relative_t.reshape(3, 1),
        flags=cv2.CALIB_ZERO_DISPARITY,
        alpha=0,
    )
    world_to_left = np.vstack([left.extrinsic, [0.0, 0.0, 0.0, 1.0]])
    return Rectification(r1, r2, p1, p2, world_to_left)


def regulate_y(left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The paper's y-regulation: both rectified y values become their mean (Kim et al. 2018, sec. III-B).

    Rectification makes corresponding points share ``y``; a pose estimator does not, so
    the two are replaced by their mean to satisfy the epipolar constraint.
    """
    y = 0.5 * (left[:, 1] + right[:, 1])
    return np.column_stack([left[:, 0], y]), np.column_stack([right[:, 0], y])


def triangulate_dlt(projections: np.ndarray, points: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Least-squares DLT triangulation from two or more views.

    Each view contributes the rows ``x p_3 - p_1`` and ``y p_3 - p_2`` (``p_k`` the rows of
    its 3x4 projection), scaled by the view's weight; the 3-D point is the right singular
    vector of the smallest singular value (Hartley & Zisserman eq. 12.2-12.3).

    Parameters
    ----------
    projections : ndarray, shape (n_views, 3, 4)
    points : ndarray, shape (n_views, n_points, 2)
        Image coordinates in the projections' units; ``nan`` marks a missing view.
    weights : ndarray, shape (n_views, n_points), optional
        Non-negative weights (detector confidence); default 1.

    Returns
    -------
    ndarray, shape (n_points, 3)
        ``nan`` where fewer than two views are available.
    """
    projections = np.asarray(projections, dtype=float)
    points = np.asarray(points, dtype=float)
    n_views, n_points = points.shape[:2]
    if projections.shape != (n_views, 3, 4):
        raise ValueError(f"projections must have shape ({n_views}, 3, 4), got {projections.shape}")
    w = np.ones((n_views, n_points)) if weights is None else np.asarray(weights, dtype=float).copy()
    valid = np.all(np.isfinite(points), axis=2) & (w > 0)
    w[~valid] = 0.0
    pts = np.where(valid[..., None], points, 0.0)
    # rows: (n_points, n_views, 2, 4)
    rows = pts[..., None] * projections[:, None, 2:3, :] - projections[:, None, :2, :]
    a = rows.transpose(1, 0, 2, 3).reshape(n_points, 2 * n_views, 4)
    # Unit rows, then the weights: the weights, not each view's scale, set the balance.
    norms = np.linalg.norm(a, axis=2, keepdims=True)
    a = np.divide(a, norms, out=np.zeros_like(a), where=norms > 0) * np.repeat(w.T, 2, axis=1)[..., None]
    _, _, vh = np.linalg.svd(a)
    homogeneous = vh[:, -1, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        world = homogeneous[:, :3] / homogeneous[:, 3:4]
    world[valid.sum(axis=0) < 2] = np.nan
    return world


def reproject(projections: np.ndarray, world: np.ndarray) -> np.ndarray:
    """Project world points with 3x4 matrices: ``(n_views, n_points, 2)``."""
    homogeneous = np.column_stack([world, np.ones(len(world))])
    image = np.einsum("vij,nj->vni", projections, homogeneous)
    with np.errstate(divide="ignore", invalid="ignore"):
        return image[..., :2] / image[..., 2:3]
