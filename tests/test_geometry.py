"""Geometry: exact projections triangulate back; rectification, y-regulation; frame invariance."""

from __future__ import annotations

import cv2
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from estimation.displacement import RailFit, merge_rail_fits, plane_displacement, rail_displacement
from estimation.geometry import (
    project_points,
    rectify_stereo,
    regulate_y,
    reproject,
    triangulate_dlt,
    undistort_points,
)
from estimation.io.calibration import Camera
from tests.conftest import make_rig


def _points(rng: np.random.Generator, n: int = 50) -> np.ndarray:
    return np.column_stack([rng.uniform(-0.8, 0.8, n), rng.uniform(-0.4, 0.4, n), rng.uniform(3.5, 4.5, n)])


def test_it_inverts_distortion_to_a_thousandth_of_a_pixel() -> None:
    rng = np.random.default_rng(0)
    cam = make_rig()[1]
    world = _points(rng)
    pixels = project_points(cam, world)
    normalised = undistort_points(cam, pixels)
    xc = world @ cam.rotation.T + cam.translation
    # 1e-3 px at f = 700 px: the iterative inversion converges far below detector noise.
    assert_allclose(normalised, xc[:, :2] / xc[:, 2:3], atol=1e-3 / 700)


def test_it_triangulates_exact_stereo_projections_back() -> None:
    rng = np.random.default_rng(1)
    cams = make_rig(yaw_deg=3.0)
    world = _points(rng)
    obs = np.stack([undistort_points(c, project_points(c, world)) for c in cams])
    found = triangulate_dlt(np.stack([c.extrinsic for c in cams]), obs)
    # Exact data: only round-off remains (depth is the worst axis, ~1e-6 m here).
    assert_allclose(found, world, atol=1e-5)
    assert_allclose(reproject(np.stack([c.extrinsic for c in cams]), found), obs, atol=1e-9)


def test_it_triangulates_from_four_views_and_ignores_missing_ones() -> None:
    rng = np.random.default_rng(2)
    cams = []
    for k, angle in enumerate((-30.0, -10.0, 10.0, 30.0)):
        a = np.radians(angle)
        rot = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
        centre = np.array([4.0 * np.sin(a), 0.0, 4.0 - 4.0 * np.cos(a)])
        cams.append(Camera(f"cam{k}", make_rig()[0].matrix, np.zeros(5), rot, -rot @ centre, (1280, 720)))
    world = _points(rng)
    obs = np.stack([undistort_points(c, project_points(c, world)) for c in cams])
    obs[0, :10] = np.nan
    obs[1, 5:15] = np.nan
    found = triangulate_dlt(np.stack([c.extrinsic for c in cams]), obs)
    assert_allclose(found, world, atol=1e-6)


def test_it_returns_nan_for_points_seen_by_one_view() -> None:
    cams = make_rig()
    world = np.array([[0.1, 0.0, 4.0]])
    obs = np.stack([undistort_points(c, project_points(c, world)) for c in cams])
    obs[1] = np.nan
    assert np.all(np.isnan(triangulate_dlt(np.stack([c.extrinsic for c in cams]), obs)))


def test_it_rectifies_exact_correspondences_onto_equal_rows() -> None:
    rng = np.random.default_rng(3)
    cams = make_rig(yaw_deg=2.0)
    rect = rectify_stereo(*cams)
    world = _points(rng)
    left = undistort_points(
        cams[0], project_points(cams[0], world), rotation=rect.rotation_left, projection=rect.projection_left
    )
    right = undistort_points(
        cams[1], project_points(cams[1], world), rotation=rect.rotation_right, projection=rect.projection_right
    )
    # Rectified rows agree to round-off; the rectified projections bring points back.
    assert_allclose(left[:, 1], right[:, 1], atol=1e-6)
    found = triangulate_dlt(rect.projections_world(), np.stack([left, right]))
    assert_allclose(found, world, atol=1e-5)


def test_it_regulates_y_to_the_mean_of_both_views() -> None:
    left, right = regulate_y(np.array([[10.0, 100.0]]), np.array([[4.0, 104.0]]))
    assert_allclose(left, [[10.0, 102.0]])
    assert_allclose(right, [[4.0, 102.0]])


def _rotation(rx: float, ry: float, rz: float) -> np.ndarray:
    return cv2.Rodrigues(np.array([rx, ry, rz]))[0]


@settings(max_examples=25, deadline=None)
@given(
    st.floats(-np.pi, np.pi),
    st.floats(-np.pi, np.pi),
    st.floats(-np.pi, np.pi),
    st.floats(-5, 5),
    st.floats(-5, 5),
    st.floats(-5, 5),
)
def test_it_gives_the_same_plane_displacement_in_any_world_frame(rx, ry, rz, tx, ty, tz) -> None:
    rng = np.random.default_rng(4)
    s = 0.2 * (1 - np.cos(np.linspace(0, 6 * np.pi, 120)))
    cloud = np.outer(s, [0.9, -0.3, 0.1]) + rng.normal(0, [0.01, 0.01, 0.3], (120, 3))
    moved = cloud @ _rotation(rx, ry, rz).T + np.array([tx, ty, tz])
    # A rigid motion preserves PCA and distances up to round-off.
    assert_allclose(plane_displacement(moved), plane_displacement(cloud), atol=1e-9)


@settings(max_examples=10, deadline=None)
@given(st.floats(-np.pi, np.pi), st.floats(-0.5, 0.5), st.floats(-2, 2))
def test_it_gives_the_same_rail_displacement_in_any_world_frame(rx, ry, tx) -> None:
    rng = np.random.default_rng(5)
    cams = make_rig()
    s = 0.2 * (1 - np.cos(np.linspace(0, 6 * np.pi, 150)))
    world = np.array([-0.3, 0.3, 4.0]) + np.outer(s, [-0.96, -0.26, 0.0])
    obs = np.stack([undistort_points(c, project_points(c, world) + rng.normal(0, 1.0, (150, 2))) for c in cams])
    conf = np.full((2, 150), 0.9)
    base = rail_displacement(cams, obs, conf)
    # Re-express the rig in another world frame: X_w' = R X_w + t.
    r, t = _rotation(rx, ry, 0.3), np.array([tx, 1.0, -0.5])
    moved = [
        Camera(c.name, c.matrix, c.distortion, c.rotation @ r.T, c.translation - c.rotation @ r.T @ t, c.size)
        for c in cams
    ]
    other = rail_displacement(moved, obs, conf)
    # The same observations in another frame: positions agree up to the arbitrary origin.
    # The iterative robust fit turns round-off of the frame change into micrometres.
    assert_allclose(other.position - other.position[0], base.position - base.position[0], atol=1e-4)


def test_it_recovers_rail_displacement_from_noisy_views() -> None:
    rng = np.random.default_rng(6)
    cams = make_rig()
    n = 280
    s = 0.2 * (1 - np.cos(np.linspace(0, 14 * 2 * np.pi, n)))
    world = np.array([-0.3, 0.3, 4.0]) + np.outer(s, [-0.96, -0.26, 0.0])
    pix = [project_points(c, world) + rng.normal(0, 2.0, (n, 2)) for c in cams]
    pix[0][5::25] += 40.0  # gross mis-detections in one view
    obs = np.stack([undistort_points(c, p) for c, p in zip(cams, pix, strict=False)])
    fit = rail_displacement(cams, obs, np.full((2, n), 0.9))
    ok = np.isfinite(fit.position)
    error = fit.position[ok] - s[ok]
    error -= np.median(error)  # the line's origin is arbitrary
    # 2 px per coordinate and view at 4 m, f = 700 px: four coordinates observe the
    # position, about 6 mm per frame; 12 mm leaves room for the rejected frames.
    assert ok.sum() > 0.95 * n
    assert np.sqrt(np.mean(error**2)) < 0.012
    assert not fit.inliers[0, 5::25].any()


def test_it_gives_each_observations_residual_and_the_direction_across_the_rail() -> None:
    rng = np.random.default_rng(16)
    cams = make_rig()
    n = 200
    s = 0.2 * (1 - np.cos(np.linspace(0, 8 * np.pi, n)))
    world = np.array([-0.3, 0.3, 4.0]) + np.outer(s, [-0.96, -0.26, 0.0])
    exact = np.stack([project_points(c, world) for c in cams])
    fit = rail_displacement(
        cams, np.stack([undistort_points(c, p) for c, p in zip(cams, exact, strict=True)]), np.full((2, n), 0.9)
    )
    residual, across = fit.pixel_residuals(cams, exact)
    # Exact projections sit on the fitted line but for its depth slope: the line is taken square
    # to the mean viewing ray (rail_displacement), which moves this rail's image by up to 0.06 px.
    assert_allclose(residual, 0.0, atol=0.1)
    assert_allclose(np.linalg.norm(across, axis=2), 1.0, rtol=1e-9)
    along = np.gradient(exact, axis=1)
    moving = np.linalg.norm(along, axis=2) > 1e-3
    # Square to the image of the rail wherever the hip moves (finite differences: 1e-3 of a unit).
    assert_allclose(np.sum(across * along, axis=2)[moving] / np.linalg.norm(along, axis=2)[moving], 0.0, atol=1e-3)
    # Observations moved off the fitted points read back as their residuals, the same 0.1 px apart.
    offset = rng.normal(0, 3.0, exact.shape)
    moved, _ = fit.pixel_residuals(cams, exact + offset)
    assert_allclose(moved, offset, atol=0.1)


def test_merge_puts_both_hips_on_one_direction_and_origin() -> None:
    s = 0.2 * (1 - np.cos(np.linspace(0, 6 * np.pi, 60)))
    d = np.array([-0.96, -0.26, 0.0])
    left = RailFit(
        s + 1.0, np.full(60, 2.0), np.zeros(3), d, np.ones((2, 60), bool), np.zeros((2, 60)), np.zeros((60, 3))
    )
    right_pos = -(s + 5.0)  # fitted with the opposite direction and another origin
    right_pos[10] = np.nan
    right = RailFit(
        right_pos, np.full(60, 1.0), np.zeros(3), -d, np.ones((2, 60), bool), np.zeros((2, 60)), np.zeros((60, 3))
    )
    position, information = merge_rail_fits([left, right])
    # Regression: a hip whose sign came out flipped used to be averaged in reversed.
    assert_allclose(position, s + 1.0, atol=1e-12)
    assert_allclose(information[[0, 10]], [3.0, 2.0])


def _pitched_rolled_rig() -> list[Camera]:
    """A pair whose right camera is pitched, rolled and yawed, 3 cm above and 1 cm ahead of the left one."""
    left = make_rig()[0]
    rotation = _rotation(0.05, 0.03, 0.04)
    centre = np.array([0.12, 0.03, 0.01])
    return [left, Camera("right", left.matrix.copy(), left.distortion, rotation, -rotation @ centre, left.size)]


def test_rectified_triangulation_lands_in_the_world_frame_on_a_pitched_and_rolled_rig() -> None:
    # Regression: the rectified projections omitted R1, which is the identity only for a yawed pair;
    # here R1 turns by about 15 degrees and the points came back up to 0.44 m away.
    rng = np.random.default_rng(7)
    cams = _pitched_rolled_rig()
    rect = rectify_stereo(*cams)
    assert np.degrees(np.arccos((np.trace(rect.rotation_left) - 1) / 2)) > 10.0
    world = _points(rng)
    left = undistort_points(
        cams[0], project_points(cams[0], world), rotation=rect.rotation_left, projection=rect.projection_left
    )
    right = undistort_points(
        cams[1], project_points(cams[1], world), rotation=rect.rotation_right, projection=rect.projection_right
    )
    # Exact correspondences: round-off only, as on the yawed rig.
    assert_allclose(triangulate_dlt(rect.projections_world(), np.stack([left, right])), world, atol=1e-5)


def test_the_rail_fit_rejects_observations_six_sigmas_off() -> None:
    # Regression: 2-D residual lengths were scaled by 1.4826 (a 1-D normal's constant) instead of
    # by the Rayleigh median 1.1774, which put Tukey's cut at about 8 sigma instead of 4.685.
    rng = np.random.default_rng(8)
    cams = make_rig()
    n, sigma = 300, 1.5
    s = 0.2 * (1 - np.cos(np.linspace(0, 10 * 2 * np.pi, n)))
    world = np.array([-0.3, 0.3, 4.0]) + np.outer(s, [-0.96, -0.26, 0.0])
    pix = [project_points(c, world) + rng.normal(0, sigma, (n, 2)) for c in cams]
    off = np.arange(3, n, 20)
    pix[0][off] += 6.0 * sigma * np.array([0.6, 0.8])  # 6 sigma away, between 4.685 and 8
    obs = np.stack([undistort_points(c, p) for c, p in zip(cams, pix, strict=True)])
    fit = rail_displacement(cams, obs, np.full((2, n), 0.9), min_scale_px=0.1)
    assert not fit.inliers[0, off].any()
    clean = np.setdiff1d(np.arange(n), off)
    # Gaussian residuals pass Tukey's 4.685 sigma cut with probability 1 - exp(-4.685^2 / 2) > 0.9999.
    assert fit.inliers[:, clean].mean() > 0.99


def test_the_rail_points_away_from_the_working_foot_when_the_start_is_mid_push() -> None:
    # Regression: a recording that kept one frame at rest and resumed near the top of a push put the
    # first five usable frames high, and the rule of the start read the hips backwards (204 %
    # displacement error on a held-out trial).
    rng = np.random.default_rng(21)
    cams = make_rig()
    d = np.array([-0.96, -0.26, 0.0])
    times = np.concatenate([[0.1], np.arange(2.2, 35.0, 0.125)])
    s = np.where(times < 1.25, 0.0, 0.15 * (1 - np.cos(2 * np.pi * (times - 1.25) / 2.5)))
    start = np.array([-0.3, 0.3, 4.0])
    world = start + np.outer(s, d)
    pix = [project_points(c, world) + rng.normal(0, 1.0, (times.size, 2)) for c in cams]
    obs = np.stack([undistort_points(c, p) for c, p in zip(cams, pix, strict=True)])
    conf = np.full((2, times.size), 0.9)
    foot = start - 0.7 * d + np.array([0.0, 0.1, 0.0])  # the plate 0.7 m back along the rail, a little below
    by_start = rail_displacement(cams, obs, conf)
    by_foot = rail_displacement(cams, obs, conf, extends_from=foot)
    # The start's rule fails here (the case this pins); the foot's gets the sign whatever the start.
    assert np.corrcoef(by_start.position, s)[0, 1] < -0.99
    assert np.corrcoef(by_foot.position, s)[0, 1] > 0.99
    # The line is taken square to the mean viewing ray (rail_displacement), some 8 degrees off this rail.
    assert by_foot.direction @ d > 0.98
