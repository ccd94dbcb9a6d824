"""estimate_pose and PoseEstimate through the Python API: a simulated study frame,
input validation, too few dots, device-model composition."""

from __future__ import annotations

import math

import numpy as np
import patterntrack as pt
import pytest


@pytest.fixture(scope="module")
def model():
    return pt.PatternModel.builtin("iphone-lidar")


def _angle_deg(Ra, Rb) -> float:
    return math.degrees(math.acos(np.clip((np.trace(Ra.T @ Rb) - 1) / 2, -1, 1)))


def _study_frame(model, key="white-wall:0:1", index=15):
    from patterntrack.camera import Camera
    from patterntrack.sim import geometry, study

    frame = list(study.cell_frames(key, seed=0, n_frames=index + 1))[index]
    cam = Camera.module_ir()
    vis = geometry.visible_dots(
        model, frame.T_world_projector, frame.surface, frame.T_world_viewer, cam
    )
    T_vp = frame.T_world_viewer.inverse() @ frame.T_world_projector
    return vis, T_vp


def test_estimates_a_simulated_study_frame(model):
    vis, T_vp = _study_frame(model)
    assert len(vis) >= 12
    rng = np.random.default_rng(0)
    pts = vis.points_viewer + rng.normal(0, 0.001, vis.points_viewer.shape)
    est = pt.estimate_pose(pts, model)
    assert est.ok, est.reason
    assert np.linalg.norm(est.t - T_vp.t) < 0.03
    assert _angle_deg(est.R, T_vp.R) < 2.0
    assert est.R.shape == (3, 3) and est.t.shape == (3,)
    assert est.matches.shape == (len(vis),)
    assert np.mean(est.matches == vis.ids) > 0.9
    assert 0.0 <= est.ambiguity <= 1.0
    assert est.inliers >= 0.9 * len(vis)
    assert est.rms >= 0.0 and est.time_s > 0.0 and est.cpu_time_s >= 0.0


def test_an_estimate_at_max_ambiguity_is_ambiguous_not_ok(model):
    # One phase: max_ambiguity applies. Strict enough that this frame's runner-up
    # makes it ambiguous; the pose is still given.
    one = model.select(model.default_phase)
    vis, T_vp = _study_frame(one)
    pts = vis.points_viewer + np.random.default_rng(1).normal(0, 0.001, vis.points_viewer.shape)
    est = pt.estimate_pose(pts, one)
    assert est.ok and not est.ambiguous, est.reason
    assert est.has_runner_up and est.ambiguity < 0.5
    assert 0.0 < est.inlier_cost < 5.0
    amb = pt.estimate_pose(pts, one, {"max_ambiguity": est.ambiguity / 2})
    assert not amb.ok and amb.ambiguous and "ambiguous" in amb.reason
    assert np.linalg.norm(amb.t - T_vp.t) < 0.03


@pytest.mark.parametrize(
    "bad, message",
    [
        (np.zeros((0, 3)), "empty"),
        (np.zeros((5, 2)), "shape"),
        (np.zeros((3, 5, 3)), "shape"),
        (np.zeros(6), "shape"),
        (np.array([[0.0, 0.0, 1.0]] * 4 + [[np.nan, 0.0, 1.0]]), "not finite"),
        (np.array([[0.0, 0.0, 1.0]] * 4 + [[np.inf, 0.0, 1.0]]), "not finite"),
        ("points", "array"),
    ],
)
def test_malformed_input_raises_value_error(model, bad, message):
    with pytest.raises(ValueError, match=message):
        pt.estimate_pose(bad, model)


def test_too_few_dots_is_not_ok(model):
    est = pt.estimate_pose(np.array([[0.0, 0.0, 1.0], [0.05, 0.0, 1.0], [0.0, 0.05, 1.0]]), model)
    assert not est.ok
    assert "too few dots" in est.reason
    assert not est


def test_random_points_give_no_confident_pose(model):
    rng = np.random.default_rng(3)
    pts = np.column_stack([rng.uniform(-0.5, 0.5, (40, 2)), np.full(40, 1.5)])
    assert not pt.estimate_pose(pts, model).ok


def test_unknown_option_raises(model):
    with pytest.raises(ValueError, match="unknown option"):
        pt.estimate_pose(np.ones((5, 3)), model, {"no_such_option": 1})


def test_device_pose_composes_the_projector_extrinsic(model):
    vis, T_vp = _study_frame(model)
    est = pt.estimate_pose(vis.points_viewer, model)
    assert est.ok
    dev = pt.DeviceModel.builtin("iphone-13-pro")
    R, t = dev.device_pose(est)
    # T_viewer_device @ T_device_projector == T_viewer_projector
    assert np.allclose(R @ dev.R, est.R, atol=1e-12)
    assert np.allclose(R @ dev.t + t, est.t, atol=1e-12)
    assert "iphone-13-pro" in pt.builtin_devices()
    with pytest.raises(ValueError, match="available"):
        pt.DeviceModel.builtin("no-such-phone")


def _study_points(model, sigma=0.001):
    vis, T_vp = _study_frame(model)
    rng = np.random.default_rng(0)
    return vis.points_viewer + rng.normal(0, sigma, vis.points_viewer.shape), T_vp


def test_more_points_than_max_points_is_not_ok(model):
    pts, _ = _study_points(model)
    est = pt.estimate_pose(pts, model, {"max_points": len(pts) - 1})
    assert not est.ok
    assert "too many points" in est.reason and "max_points" in est.reason
    assert est.matches.shape == (len(pts),) and (est.matches == -1).all()
    assert pt.estimate_pose(pts, model, {"max_points": len(pts)}).ok
    big = np.random.default_rng(1).uniform(-1, 1, (pt.PoseOptions().max_points + 1, 3))
    big[:, 2] += 2.0
    est = pt.estimate_pose(big, model)
    assert not est.ok and "too many points" in est.reason
    assert est.cpu_time_s < 0.05  # refused before any search (a bound, not a timing target)


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("max_rms", float("nan"), "max_rms: must be finite"),
        ("depth_sigma_rel", -0.001, "depth_sigma_rel: must be in"),
        ("good_fraction", 1.5, "good_fraction: must be in"),
        ("refine_iterations", 2.5, "refine_iterations: is a count"),
        ("use_symmetry", 3, "use_symmetry: is a flag"),
        ("alpha", 0.0, "alpha: must be in \\(0, 1\\]"),
        ("max_speed", float("inf"), "max_speed: must be finite"),
        ("thorough_max_squares", "many", "thorough_max_squares: expected a number"),
    ],
)
def test_bad_options_are_refused_naming_the_field(model, field, value, message):
    with pytest.raises(ValueError, match=message):
        pt.PoseOptions(**{field: value})
    with pytest.raises(ValueError, match=message):
        pt.estimate_pose(np.ones((5, 3)), model, {field: value})
    with pytest.raises(ValueError, match=message):
        pt.Tracker(model, {field: value})
    opts = pt.PoseOptions()
    with pytest.raises(ValueError, match=message):
        setattr(opts, field, value)


def test_options_relations_are_checked(model):
    with pytest.raises(ValueError, match="fast_min_squares: must be at most"):
        pt.PoseOptions(fast_min_squares=9, fast_max_squares=8)
    with pytest.raises(ValueError, match="min_points: must be at most max_points"):
        pt.estimate_pose(np.ones((5, 3)), model, {"min_points": 100, "max_points": 50})


def test_pose_options_expose_every_field_with_limits_and_units():
    fields = pt.PoseOptions.fields()
    names = [f["name"] for f in fields]
    assert len(names) == len(set(names))
    opts = pt.PoseOptions()
    d = opts.to_dict()
    assert list(d) == names
    for f in fields:
        assert f["min"] <= f["default"] <= f["max"], f
        assert getattr(opts, f["name"]) == f["default"]
        assert f["help"]
    # The tracker's settings and the estimator's noise model are all there.
    for name in ("max_speed", "twin_switch", "research_margin", "max_turn_rate", "depth_sigma_rel"):
        assert name in d
    assert sum(1 for f in fields if f["unit"] == "m/s") >= 1
    o = pt.PoseOptions(depth_sigma_rel=0.005, thorough_max_squares=40)
    assert o.depth_sigma_rel == 0.005 and o.thorough_max_squares == 40
    assert "depth_sigma_rel=0.005" in repr(o)


def test_options_object_and_dict_give_the_same_estimate(model):
    pts, T_vp = _study_points(model)
    a = pt.estimate_pose(pts, model, pt.PoseOptions(depth_sigma_const=0.004))
    b = pt.estimate_pose(pts, model, {"depth_sigma_const": 0.004})
    assert a.ok and b.ok
    assert np.array_equal(a.R, b.R) and np.array_equal(a.t, b.t)
    tr = pt.Tracker(model, pt.PoseOptions(max_speed=3.0), alpha=0.9)
    assert tr.update(pts, 0.0).ok


_LONG_ESTIMATE = r"""
import sys, time
import numpy as np
import patterntrack as pt
model = pt.PatternModel.builtin("iphone-lidar")
rng = np.random.default_rng(0)
# A dense lattice of points fits many squares; an exhaustive search over all of them.
g = np.stack(np.meshgrid(np.arange(60), np.arange(60)), -1).reshape(-1, 2) * 0.011
pts = np.column_stack([g - g.mean(0), np.full(len(g), 1.2)]) + rng.normal(0, 2e-4, (len(g), 3))
opts = {"squares_max_candidates": 1000000, "thorough_max_squares": 1000000,
        "fast_max_squares": 1000000, "thorough_min_squares": 1000000,
        "fast_min_squares": 1000000, "thorough_classes_expanded": 1000000,
        "thorough_quick_refine": 1000}
print("start", flush=True)
t0 = time.monotonic()
try:
    pt.estimate_pose(pts, model, opts)
    print("returned", time.monotonic() - t0, flush=True)
except KeyboardInterrupt:
    print("interrupted", time.monotonic() - t0, flush=True)
    sys.exit(3)
"""


def test_ctrl_c_interrupts_a_long_estimate():
    import signal
    import subprocess
    import sys
    import time

    proc = subprocess.Popen(
        [sys.executable, "-c", _LONG_ESTIMATE], stdout=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout.readline().strip() == "start"
        time.sleep(1.5)  # well inside the search (it runs for minutes)
        assert proc.poll() is None, "the estimate ended before the interrupt"
        sent = time.monotonic()
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=10)
        waited = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 3, out
    assert out.startswith("interrupted"), out
    assert waited < 5.0
