"""Radiometry and sensor model sanity."""

import numpy as np
import patterntrack as pt
import pytest
from patterntrack.camera import Camera
from patterntrack.sim.geometry import Surface, look_at, visible_dots
from patterntrack.sim.render import (
    Emitter,
    Sensor,
    Spots,
    ambient_electrons,
    dot_covariances,
    dot_electrons,
    dot_irradiance,
    expose,
    render_spots,
    row_weights,
    surface_preset,
    vignetting,
)

MODEL = pt.PatternModel.builtin("iphone-lidar", "rows-2-6-10-14")  # one phase
CAM = Camera.module_ir()
SENSOR = Sensor()
EMITTER = Emitter()


def _wall(name="white-wall"):
    return Surface(np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 0, 1.0]), (3.0, 3.0), name)


def _at(dist, x=0.0):
    return look_at([x, -dist, 0.0], [x, 0.0, 0.0], up=[0, 0, 1])


def _dots(proj_dist, view_dist, name="white-wall", emitter=EMITTER, sensor=SENSOR):
    wall = _wall(name)
    T_wp, T_wv = _at(proj_dist, 0.01), _at(view_dist, -0.01)
    vis = visible_dots(MODEL, T_wp, wall, T_wv, CAM)
    e = dot_electrons(vis, wall, surface_preset(name), T_wp, T_wv, CAM, sensor, emitter)
    cov = dot_covariances(vis, wall, T_wp, T_wv, CAM, sensor, emitter)
    return vis, e, cov


def _central(vis):
    return int(np.argmin(np.linalg.norm(vis.pixels - [CAM.cx, CAM.cy], axis=1)))


def test_irradiance_falls_with_projector_range_squared_and_incidence_cosine():
    near, _, _ = _dots(0.5, 1.0)
    far, _, _ = _dots(1.0, 1.0)
    common, i, j = np.intersect1d(near.ids, far.ids, return_indices=True)
    ratio = dot_irradiance(near, EMITTER)[i] / dot_irradiance(far, EMITTER)[j]
    expect = (far.range_projector[j] / near.range_projector[i]) ** 2
    np.testing.assert_allclose(ratio, expect, rtol=1e-9)
    assert np.all(np.abs(ratio - 4) < 0.2)
    # the incidence cosine: same range, oblique vs normal
    e = dot_irradiance(near, EMITTER) * near.range_projector**2 / np.cos(near.incidence)
    np.testing.assert_allclose(e, e[0], rtol=1e-9)


def test_collected_energy_falls_with_viewer_distance_squared():
    v1, e1, _ = _dots(1.0, 0.5)
    v2, e2, _ = _dots(1.0, 1.0)
    _, i, j = np.intersect1d(v1.ids, v2.ids, return_indices=True)
    assert len(i) > 10

    def per_sr(v, e, k):  # remove distance, viewing cosine and vignetting
        return (
            e[k] * v.range_viewer[k] ** 2 / np.cos(v.view_angle[k]) / vignetting(CAM, v.pixels[k])
        )

    np.testing.assert_allclose(per_sr(v1, e1, i), per_sr(v2, e2, j), rtol=0.01)
    a, b = _central(v1), _central(v2)
    assert e1[a] / e2[b] == pytest.approx(4.0, rel=0.05)


def test_peak_falls_with_projector_range_once_the_footprint_is_resolved():
    wide = Emitter(divergence_fwhm_rad=6e-3)  # blurry dots: footprint >> PSF
    pk = []
    for rp in (0.5, 1.0, 1.5):
        vis, e, cov = _dots(rp, 0.5, emitter=wide)
        _, (tr,) = render_spots(CAM, [Spots(vis.pixels, cov, e)])
        pk.append(np.median(tr.peak_e))
    assert pk[0] > pk[1] > pk[2]
    assert pk[0] / pk[2] > 3  # approaching the 1/r^2 law (9) as the footprint dominates


def test_concrete_is_dimmer_than_the_white_wall():
    vw, ew, cw = _dots(1.0, 1.0, "white-wall")
    vc, ec, cc = _dots(1.0, 1.0, "concrete-sidewalk")
    assert np.median(ec) < 0.45 * np.median(ew)
    res = []
    for vis, e, cov, name in ((vw, ew, cw, "white-wall"), (vc, ec, cc, "concrete-sidewalk")):
        img, truths = render_spots(CAM, [Spots(vis.pixels, cov, e)])
        amb = ambient_electrons(CAM, SENSOR, _at(1.0, -0.01), _wall(name), surface_preset(name))
        expose(img + amb, SENSOR, None, truths)
        res.append(np.median(truths[0].peak_snr))
    assert res[1] < 0.5 * res[0]


def test_saturation_clips_and_is_flagged():
    hot = Emitter(power_per_dot_w=5e-3)
    vis, e, cov = _dots(0.5, 0.5, emitter=hot)
    img, truths = render_spots(CAM, [Spots(vis.pixels, cov, e)])
    out = expose(img, SENSOR, None, truths)
    assert out.image.max() == 255
    pk = truths[0].peak_pixel
    assert out.saturated[pk[:, 1], pk[:, 0]].all()
    s16 = Sensor(output_bits=16)
    out16 = expose(img, s16, None)
    assert out16.image.max() == 1023 << 6


def test_shot_and_read_noise_statistics():
    flat = np.full((200, 300), 400.0)
    out = expose(flat, Sensor(output_bits=16, black_level_dn=64), np.random.default_rng(1))
    e = (out.image.astype(float) / 64 - 64) / SENSOR.gain_dn_per_e
    assert e.mean() == pytest.approx(400, rel=0.01)
    expect = 400 + SENSOR.read_noise_e**2 + (1 / SENSOR.gain_dn_per_e) ** 2 / 12
    assert e.var() == pytest.approx(expect, rel=0.05)
    clean = expose(flat, Sensor(output_bits=16), None)
    assert np.ptp(clean.image) == 0


def test_vignetting_darkens_the_corners():
    wall = _wall()
    amb = ambient_electrons(CAM, SENSOR, _at(1.0), wall, surface_preset("white-wall"))
    centre = amb[170:190, 310:330].mean()
    corner = amb[:20, :20].mean()
    ray = CAM.unproject(np.array([[10.0, 10.0]]))[0]
    # cos^4 vignetting (x the longer slant path's constant radiance: none for Lambertian)
    assert corner / centre == pytest.approx(ray[2] ** 4, rel=0.05)


def test_rolling_shutter_band():
    full = row_weights(360, SENSOR, 7.6e-3, 2e-3)
    np.testing.assert_allclose(full, 1.0)
    part = row_weights(360, SENSOR, 2e-3, 2e-3)
    lit = np.flatnonzero(part > 0)
    assert 0 < len(lit) < 360 and lit[0] == 0
    assert np.all(np.diff(part) <= 1e-12)  # later rows open later and see less of the pulse


def test_rendered_spot_centroid_is_unbiased():
    px = np.array([[100.3, 50.7], [200.0, 100.5], [300.9, 200.2]])
    cov = np.array([[[0.5, 0.1], [0.1, 0.8]]] * 3)
    img, (tr,) = render_spots(CAM, [Spots(px, cov, np.full(3, 1000.0))])
    np.testing.assert_allclose(tr.centroid, px, atol=2e-3)
    assert img.sum() == pytest.approx(3000, rel=1e-3)


def test_defocus_widens_spots_away_from_the_focus_distance():
    _, _, sharp = _dots(1.0, 0.5)
    _, _, focused = _dots(1.0, 0.5, sensor=Sensor(focus_distance_m=0.5))
    _, _, blurred = _dots(1.0, 0.5, sensor=Sensor(focus_distance_m=0.15))
    np.testing.assert_allclose(focused, sharp, rtol=1e-6, atol=1e-9)
    assert np.all(blurred[:, 0, 0] > sharp[:, 0, 0] + 0.5)
