"""camera.json semantics (the SDK's one definition, shared vectors with the C++ camera
model) and projection with OpenCV's lens models."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
from patterntrack.camera import Camera, CameraError


def _pinhole_formula(cam, P):
    """The docstring's pinhole model written out independently of OpenCV."""
    k1, k2, p1, p2, k3 = cam.dist_full
    x, y = P[:, 0] / P[:, 2], P[:, 1] / P[:, 2]
    r2 = x * x + y * y
    rad = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.column_stack([cam.fx * xd + cam.cx, cam.fy * yd + cam.cy])


def _fisheye_formula(cam, P):
    k1, k2, k3, k4 = cam.dist_full
    x, y = P[:, 0] / P[:, 2], P[:, 1] / P[:, 2]
    r = np.hypot(x, y)
    th = np.arctan(r)
    thd = th * (1 + k1 * th**2 + k2 * th**4 + k3 * th**6 + k4 * th**8)
    s = np.where(r > 0, thd / np.where(r > 0, r, 1), 1.0)
    return np.column_stack([cam.fx * x * s + cam.cx, cam.fy * y * s + cam.cy])


PINHOLE = Camera(
    640, 360, 500.0, 498.0, 321.2, 178.9, "pinhole", (-0.28, 0.09, 5e-4, -3e-4, -0.012)
)
FISHEYE = Camera(640, 360, 545.0, 545.0, 319.5, 179.5, "fisheye", (0.02, -0.01, 0.003, -0.001))


def _points(n=500, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform([-0.6, -0.35, 0.5], [0.6, 0.35, 1.5], (n, 3))


@pytest.mark.parametrize("cam,formula", [(PINHOLE, _pinhole_formula), (FISHEYE, _fisheye_formula)])
def test_projection_follows_documented_formula(cam, formula):
    P = _points()
    np.testing.assert_allclose(cam.project(P), formula(cam, P), atol=1e-9)


@pytest.mark.parametrize("cam", [PINHOLE, FISHEYE, Camera.module_ir()])
def test_unproject_inverts_project(cam):
    px = cam.pixel_grid()[::97]
    rays = cam.unproject(px)
    assert np.isfinite(rays).all()
    np.testing.assert_allclose(np.linalg.norm(rays, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(cam.project(rays), px, atol=1e-6)


def test_unimageable_points_are_nan():
    cam = Camera.module_ir()
    px = cam.project(np.array([[0.0, 0.0, -1.0], [0.1, 0.0, 0.0], [np.nan, 0, 1], [0.1, 0.1, 1]]))
    assert np.isnan(px[:3]).all() and np.isfinite(px[3]).all()


def test_points_past_the_fold_of_the_lens_model_do_not_project():
    # k1 = -0.5: r (1 - 0.5 r^2) stops growing at r = sqrt(2/3); past it pixels would fold back
    cam = Camera(640, 360, 300.0, 300.0, 320, 180, "pinhole", (-0.5,))
    assert cam.max_radius == pytest.approx(math.sqrt(2 / 3))
    px = cam.project(np.array([[0.7, 0.0, 1.0], [1.2, 0.0, 1.0]]))
    assert np.isfinite(px[0]).all() and np.isnan(px[1]).all()
    # a pixel beyond the fold's image has no inverse
    edge = cam.project(np.array([[cam.max_radius * 0.999, 0, 1]]))[0, 0]
    assert np.isnan(cam.unproject(np.array([[edge + 20, 180.0]]))).all()


def test_json_round_trip(tmp_path):
    p = tmp_path / "camera.json"
    PINHOLE.save(p)
    obj = json.loads(p.read_text())
    assert set(obj) == {"width", "height", "fx", "fy", "cx", "cy", "model", "dist"}
    back = Camera.load(p)
    assert back == PINHOLE
    assert back.dist == PINHOLE.dist


def test_short_dist_is_zero_padded():
    cam = Camera(640, 360, 500, 500, 320, 180, "pinhole", (-0.1,))
    np.testing.assert_array_equal(cam.dist_full, [-0.1, 0, 0, 0, 0])


VECTORS = sorted((Path(__file__).resolve().parents[1] / "vectors" / "camera").glob("*.json"))


def test_camera_vectors_are_there():
    verdicts = [json.loads(p.read_text())["verdict"] for p in VECTORS]
    assert verdicts.count("ok") >= 4 and verdicts.count("error") >= 15


@pytest.mark.parametrize("vector", VECTORS, ids=[p.stem for p in VECTORS])
def test_camera_json_vectors(tmp_path, vector):
    # The same vectors as the C++ camera model's test (tests/cpp/core/test_camera_model.cpp).
    v = json.loads(vector.read_text())
    p = tmp_path / "camera.json"
    p.write_text(v["text"])
    if v["verdict"] == "error":
        with pytest.raises(CameraError) as e:
            Camera.load(p)
        assert str(p) in str(e.value) and v["error"] in str(e.value)
        return
    cam = Camera.load(p)
    assert cam == Camera.from_dict(json.loads(v["text"]))
    assert cam.max_radius == pytest.approx(v["max_radius"], rel=1e-9)
    px = cam.project(np.array(v["points"]))
    for got, want in zip(px, v["pixels"]):
        if want is None:
            assert np.isnan(got).all()
        else:
            np.testing.assert_allclose(got, want, atol=1e-7)


@pytest.mark.parametrize(
    "args,needle",
    [
        ((640, 360, math.nan, 500.0, 320, 180), "'fx' must be finite"),
        ((640, 360, 500.0, 500.0, 320, 180, "pinhole", (math.inf,)), "'dist' must be finite"),
        ((True, 360, 500.0, 500.0, 320, 180), "'width' must be an integer"),
        ((640, np.int64(0), 500.0, 500.0, 320, 180), "'height' must be an integer"),
        ((640, 360, 500.0, 500.0, 320, 180, "pinhole", object()), "not a JSON value"),
    ],
)
def test_cameras_built_in_python_follow_the_same_rules(args, needle):
    with pytest.raises(CameraError, match=needle):
        Camera(*args)


def test_numpy_values_are_taken_and_normalised():
    cam = Camera(np.int32(640), 360, np.float32(500), 500.0, 320, 180, "pinhole", np.zeros(2))
    assert type(cam.width) is int and type(cam.fx) is float and cam.dist == (0.0, 0.0)


def test_changed_fields_are_checked_again():
    cam = Camera(640, 360, 300.0, 300.0, 320, 180, "pinhole", ())
    assert cam.max_radius == 10.0
    cam.dist = (-0.5,)
    assert cam.max_radius == pytest.approx(math.sqrt(2 / 3))


def test_missing_keys_and_bad_json(tmp_path):
    p = tmp_path / "camera.json"
    p.write_text('{"width": 640}')
    with pytest.raises(CameraError, match="missing key.*height"):
        Camera.load(p)
    p.write_text("{not json")
    with pytest.raises(CameraError, match="not valid JSON"):
        Camera.load(p)
    with pytest.raises(CameraError, match="cannot read"):
        Camera.load(tmp_path / "absent.json")


def test_scaled_keeps_the_field_of_view():
    cam = Camera.module_ir()
    half = cam.scaled(320, 180)
    ray = np.array([[0.3, -0.2, 1.0]])
    np.testing.assert_allclose(half.project(ray), (cam.project(ray) + 0.5) / 2 - 0.5, atol=1e-9)
