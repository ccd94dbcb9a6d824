"""The simulator's truth is self-consistent, deterministic and flags its effects."""

import numpy as np
import patterntrack as pt
import pytest
from patterntrack.capture import Capture, truth_peers
from patterntrack.sim.render import Sensor
from patterntrack.sim.scenes import (
    SceneOptions,
    own_projector_extrinsic,
    scene_by_name,
    simulate,
    write_simulation,
)

MODEL = pt.PatternModel.builtin("iphone-lidar", "rows-2-6-10-14")  # the phase the sim shows

# Noise off, no ambient light, no dark current, a 16-bit ADC: the image holds the
# dots' energy alone, finely quantised, so centroids can be measured from the PNG.
EXACT = Sensor(
    adc_bits=16,
    output_bits=16,
    gain_dn_per_e=4 * 65535 / 10000.0,
    black_level_dn=0.0,
    dark_current_e_s=0.0,
)


def _reproject(camera, plane, R, t, ids):
    """Dot pixels from the truth pose alone: model ray -> plane -> camera.json."""
    d = MODEL.rays[ids] @ R.T
    n, dd = plane["n"], plane["d"]
    s = (dd - n @ t) / (d @ n)
    pts = t + s[:, None] * d
    return camera.project(pts), pts


def _measured_centroids(img, centres, others, r=8):
    """Intensity-weighted centroids from the image, for isolated spots fully inside."""
    H, W = img.shape
    out = np.full(centres.shape, np.nan)
    for k, (u, v) in enumerate(centres):
        dist = np.linalg.norm(others - [u, v], axis=1)
        if np.sum(dist < 2 * r + 1) > 1:
            continue
        iu, iv = int(round(u)), int(round(v))
        if iu - r < 0 or iv - r < 0 or iu + r >= W or iv + r >= H:
            continue
        win = img[iv - r : iv + r + 1, iu - r : iu + r + 1].astype(np.float64)
        vv, uu = np.mgrid[iv - r : iv + r + 1, iu - r : iu + r + 1]
        out[k] = [(win * uu).sum() / win.sum(), (win * vv).sum() / win.sum()]
    return out


@pytest.mark.parametrize(
    "scene,distortion,partial",
    [
        ("wall", "none", False),
        ("study:concrete-sidewalk:30:1.5", "radial", False),
        ("table", "fisheye", False),
        ("study:tile-floor:90:0.5", "none", True),
    ],
)
def test_noise_free_truth_reprojects_within_a_hundredth_of_a_pixel(
    tmp_path, scene, distortion, partial
):
    opts = SceneOptions(
        noise=False,
        ambient=False,
        depth=False,
        distortion=distortion,
        partial=partial,
        sensor=EXACT,
    )
    out = write_simulation(tmp_path / "cap", scene, 3, seed=4, options=opts)
    cap = Capture(out)
    n_checked = n_measured = 0
    for fr in cap:
        peers = truth_peers(fr.meta)
        assert len(peers) == 1
        p = peers[0]
        assert len(p.ids) > (4 if partial else 10)
        px, pts = _reproject(cap.camera, fr.plane, p.R, p.t, p.ids)
        assert np.abs(px - p.pixels).max() < 0.01
        np.testing.assert_allclose(pts, p.points, atol=1e-6)
        # the rendered spots, measured from the written PNG
        meas = _measured_centroids(fr.image, p.centroids, p.centroids)
        ok = np.isfinite(meas[:, 0])
        assert ok.sum() >= 5
        assert np.abs(meas[ok] - p.centroids[ok]).max() < 0.01
        if not partial:  # spots not cut by the image border sit exactly on the truth pixel
            inner = cap.camera.in_image(p.pixels, margin=6)
            assert np.abs(p.centroids[inner] - p.pixels[inner]).max() < 0.01
            assert np.abs(meas[ok] - p.pixels[ok]).max() < 0.01
        n_checked += len(p.ids)
        n_measured += int(ok.sum())
    assert n_checked > 15 and n_measured > 10


def _frames(scene, n, seed, opts):
    return [(f.image, f.depth_mm, f.meta) for f in simulate(scene, n, seed, opts)]


def test_deterministic_by_seed_and_prefix_stable():
    opts = SceneOptions(
        partial=True, collision=True, own_pattern=True, outliers=True, occluder=True
    )
    a = _frames("table", 3, 11, opts)
    b = _frames("table", 3, 11, opts)
    c = _frames("table", 1, 11, opts)
    d = _frames("table", 1, 12, opts)
    for (ia, da, ma), (ib, db, mb) in zip(a, b):
        np.testing.assert_array_equal(ia, ib)
        np.testing.assert_array_equal(da, db)
        assert ma == mb
    np.testing.assert_array_equal(a[0][0], c[0][0])
    assert a[0][2] == c[0][2]
    assert not np.array_equal(a[0][0], d[0][0])


def test_effects_are_flagged_in_truth():
    opts = SceneOptions(
        partial=True, collision=True, own_pattern=True, outliers=True, occluder=True, depth=False
    )
    saw_outliers = False
    for fr in simulate("table", 4, 2, opts):
        t = fr.meta["truth"]
        assert t["flags"]["collision"] and t["flags"]["own_pattern"] and t["flags"]["occluded"]
        roles = {p["id"]: p["role"] for p in t["peers"]}
        assert roles == {"peer-1": "peer", "peer-2": "collision", "own": "own"}
        own = next(p for p in truth_peers(fr.meta) if p.role == "own")
        ext = own_projector_extrinsic()
        np.testing.assert_allclose(own.R, ext.R, atol=1e-9)
        np.testing.assert_allclose(own.t, ext.t, atol=1e-9)
        peer = truth_peers(fr.meta)[0]
        assert t["flags"]["partial"] and peer.lit_rows is not None
        lo, hi = peer.lit_rows
        if len(peer.ids):
            assert peer.pixels[:, 1].min() > lo - 6 and peer.pixels[:, 1].max() < hi + 6
        saw_outliers |= len(t["outliers"]) > 0
        assert fr.meta["slot"] == 0 and fr.meta["exposure_s"] > 0 and fr.meta["row_time_s"] > 0
    assert saw_outliers


def test_timestamps_follow_the_frame_rate():
    ts = [f.meta["timestamp_s"] for f in simulate("wall", 4, 0, SceneOptions(depth=False))]
    np.testing.assert_allclose(np.diff(ts), 1 / 30, atol=1e-9)


def test_unknown_scene_is_refused():
    with pytest.raises(ValueError, match="unknown scene"):
        scene_by_name("kitchen")
    with pytest.raises(ValueError, match="unknown study surface"):
        scene_by_name("study:marble:30:1.0")
    with pytest.raises(ValueError, match="distortion"):
        SceneOptions(distortion="barrel")


def test_model_error_moves_the_dots_off_the_model_rays():
    opts = SceneOptions(noise=False, depth=False, ambient=False, model_error_rad=2e-3)
    fr = next(simulate("wall", 1, 0, opts))
    p = truth_peers(fr.meta)[0]
    rays = (p.points - p.t) @ p.R  # back into the projector frame
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    ang = np.arccos(np.clip(np.sum(rays * MODEL.rays[p.ids], axis=1), -1, 1))
    assert 1e-3 < np.sqrt(np.mean(ang**2)) < 3e-3
    with pytest.raises(ValueError, match="model_error_rad"):
        SceneOptions(model_error_rad=-1.0)
