"""Rotated square regions of interest and the one affine crop both pose models use."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: MediaPipe's RectTransformation: the region is the body's extent scaled by this.
ROI_SCALE = 1.25


@dataclass(frozen=True)
class Roi:
    """A rotated square region: centre and side in pixels, rotation in radians."""

    cx: float
    cy: float
    size: float
    rotation: float


def crop_transform(roi: Roi, width: int, height: int) -> np.ndarray:
    """Affine map from image pixels to a ``width x height`` crop of ``roi``, upright, its side fitting the shorter edge.

    The image is rotated by ``-rotation`` about the region's centre, so the body stands
    upright in the crop, and scaled by ``min(width, height) / size``.
    """
    scale = min(width, height) / roi.size
    cos, sin = math.cos(roi.rotation) * scale, math.sin(roi.rotation) * scale
    return np.array(
        [
            [cos, sin, width / 2 - cos * roi.cx - sin * roi.cy],
            [-sin, cos, height / 2 + sin * roi.cx - cos * roi.cy],
        ]
    )


def roi_from_points(centre: np.ndarray, scale_point: np.ndarray, *, extent: float) -> Roi:
    """MediaPipe's AlignmentPointsRects + RectTransformation: upright along centre->scale point, x1.25."""
    dx, dy = scale_point - centre
    rotation = math.pi / 2 - math.atan2(-dy, dx)
    rotation = (rotation + math.pi) % (2 * math.pi) - math.pi
    return Roi(float(centre[0]), float(centre[1]), float(extent * ROI_SCALE), rotation)
