"""Simulator geometry: poses, surfaces, occluders, visible dots."""

import math

import numpy as np
import patterntrack as pt
import pytest
from patterntrack.camera import Camera
from patterntrack.sim.geometry import (
    Plane,
    Pose,
    RectOccluder,
    SphereOccluder,
    Surface,
    look_at,
    rotation_about,
    visible_dots,
)

MODEL = pt.PatternModel.builtin("iphone-lidar", "rows-2-6-10-14")  # one phase
CAM = Camera.module_ir()
# a wall y = 0 facing -y (towards the devices), 3 x 2.4 m
WALL = Surface(np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 0, 1.0]), (1.5, 1.2), "white-wall")


def _facing_wall(dist, x=0.0, roll=0.0):
    return look_at([x, -dist, 0.0], [x, 0.0, 0.0], up=[0, 0, 1], roll=roll)


def test_pose_algebra_and_dict_round_trip():
    A = Pose(rotation_about([1, 2, 3], 0.7), np.array([0.1, -0.2, 0.3]))
    B = Pose(rotation_about([0, 1, 0], -1.1), np.array([1.0, 0.0, 2.0]))
    x = np.array([[0.3, 0.4, 0.5], [1.0, -1.0, 2.0]])
    np.testing.assert_allclose((A @ B).apply(x), A.apply(B.apply(x)), atol=1e-12)
    np.testing.assert_allclose((A @ A.inverse()).R, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(A.apply(x), x @ A.R.T + A.t, atol=1e-12)
    back = Pose.from_dict(A.to_dict())
    np.testing.assert_allclose(back.R, A.R)
    np.testing.assert_allclose(back.t, A.t)
    with pytest.raises(ValueError, match="rotation"):
        Pose(np.diag([1.0, 1.0, -1.0]), np.zeros(3))
    with pytest.raises(ValueError, match="3x3"):
        Pose.from_dict({"R": [[1, 0], [0, 1]], "t": [0, 0, 0]})


def test_plane_transform_keeps_points_on_it():
    pl = WALL.plane
    T = Pose(rotation_about([0.3, 1, 0.2], 0.9), np.array([0.5, -1.0, 0.2]))  # T_b_a
    pts = np.array([[0.2, 0.0, 0.3], [-1.0, 0.0, 0.9]])
    np.testing.assert_allclose(pl.transformed(T).distance(T.apply(pts)), 0.0, atol=1e-12)
    assert Plane([0, 0, 2.0], 4.0).d == pytest.approx(2.0)


def test_visible_dots_are_consistent():
    T_wp = _facing_wall(1.0, x=0.05, roll=0.4)
    T_wv = _facing_wall(0.8, x=-0.1)
    vis = visible_dots(MODEL, T_wp, WALL, T_wv, CAM)
    assert 30 < len(vis) < 144
    # on the wall, inside the image, along their model rays
    np.testing.assert_allclose(WALL.plane.distance(vis.points_world), 0.0, atol=1e-12)
    assert CAM.in_image(vis.pixels).all()
    np.testing.assert_allclose(CAM.project(vis.points_viewer), vis.pixels, atol=1e-9)
    np.testing.assert_allclose(
        T_wv.inverse().apply(vis.points_world), vis.points_viewer, atol=1e-12
    )
    dirs = T_wp.inverse().apply(vis.points_world)
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    np.testing.assert_allclose(dirs, MODEL.rays[vis.ids], atol=1e-12)
    np.testing.assert_allclose(
        np.cos(vis.incidence), np.abs(T_wp.rotate(MODEL.rays[vis.ids]) @ WALL.normal), atol=1e-12
    )
    np.testing.assert_allclose(
        vis.range_projector, np.linalg.norm(vis.points_world - T_wp.t, axis=1), atol=1e-12
    )


def test_surface_edges_cut_the_pattern():
    small = Surface(np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 0, 1.0]), (0.12, 0.08))
    T_wp, T_wv = _facing_wall(1.0), _facing_wall(1.0, x=0.02)
    full = visible_dots(MODEL, T_wp, WALL, T_wv, CAM)
    cut = visible_dots(MODEL, T_wp, small, T_wv, CAM)
    assert 0 < len(cut) < len(full)
    assert small.contains(cut.points_world).all()
    assert set(cut.ids) <= set(full.ids)


def test_occluders_cast_shadows_and_hide_dots():
    T_wp, T_wv = _facing_wall(1.0), _facing_wall(1.0, x=0.2)
    free = visible_dots(MODEL, T_wp, WALL, T_wv, CAM)
    # a sphere half way along the projector's axis: its shadow removes the central dots
    ball = SphereOccluder(np.array([0.0, -0.5, 0.0]), 0.05)
    shadowed = visible_dots(MODEL, T_wp, WALL, T_wv, CAM, occluders=(ball,))
    assert len(shadowed) < len(free)
    gone = np.isin(free.ids, shadowed.ids, invert=True)
    rays = T_wp.rotate(MODEL.rays[free.ids[gone]])
    shadow = np.isfinite(ball.intersect(T_wp.t, rays))
    hidden = ball.intersect(free.points_world[gone], T_wv.t - free.points_world[gone]) < 1
    assert shadow.any() and hidden.any() and (shadow | hidden).all()
    # a board in front of the viewer hides everything on its left half of the view
    board = RectOccluder(
        np.array([0.15, -0.9, 0.0]), np.array([1.0, 0, 0]), np.array([0, 0, 1.0]), (0.1, 0.5)
    )
    hidden = visible_dots(MODEL, T_wp, WALL, T_wv, CAM, occluders=(board,))
    assert len(hidden) < len(free)


def test_nothing_visible_from_behind_or_facing_away():
    T_wp = _facing_wall(1.0)
    behind = look_at([0.0, 1.0, 0.0], [0.0, 0.0, 0.0], up=[0, 0, 1])
    assert len(visible_dots(MODEL, T_wp, WALL, behind, CAM)) == 0
    away = look_at([0.0, -1.0, 0.0], [0.0, -2.0, 0.0], up=[0, 0, 1])
    assert len(visible_dots(MODEL, away, WALL, _facing_wall(1.0), CAM)) == 0


def test_look_at_points_the_axis_and_rolls():
    T = look_at([1.0, 2.0, 3.0], [1.0, 3.0, 3.0], up=[0, 0, 1], roll=math.pi / 2)
    np.testing.assert_allclose(T.axis, [0, 1, 0], atol=1e-12)
    T0 = look_at([1.0, 2.0, 3.0], [1.0, 3.0, 3.0], up=[0, 0, 1])
    np.testing.assert_allclose(T0.R[:, 1], [0, 0, -1], atol=1e-12)  # image down = world down
