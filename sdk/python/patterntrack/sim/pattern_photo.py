"""Simulated IR photo of an emitter's dot pattern on a floor (for pattern calibration).

A still photo, not a tracking frame: the emitter held ~0.5-0.9 m above a floor, the
camera beside it looking the same way, a long exposure that integrates the four
emission phases with unequal shares (``phase_brightness``, the share of the
exposure each phase got). Radiometry, spot shapes, ambient light and sensor noise
are the simulator's (patterntrack.sim.render). Figures made from these photos are
simulated.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import pattern_geometry as pg
from ..camera import Camera
from . import render
from .geometry import Pose, Surface, look_at, visible_dots

__all__ = ["PhotoTruth", "render_pattern_photo"]


@dataclass
class PhotoTruth:
    lattice_ids: np.ndarray  # (K,) dots in the image
    pixels: np.ndarray  # (K, 2) their noise-free centroids
    T_world_projector: Pose
    T_world_viewer: Pose


class _Rays:
    def __init__(self, rays):
        self.rays = rays


def render_pattern_photo(
    rays: np.ndarray,
    camera: Camera,
    rng: np.random.Generator,
    phase_brightness=(1.0, 0.7, 0.5, 0.3),
    surface_name: str = "gray-table",
    emissions: int = 12,
    exposure_s: float = 0.2,
    blur_px: float = 1.1,
) -> tuple[np.ndarray, PhotoTruth]:
    """(uint8 image, truth) of the (576, 3) lattice rays (emitter frame, lattice order)
    on a floor, emitter height 0.55-0.85 m, tilted up to ~14 deg, camera within 8 cm.
    The exposure (exposure_s) integrates `emissions` emissions of each phase (12 at a
    60 Hz cycle in 0.2 s), each scaled by its phase_brightness; a phase with
    brightness 0 is not in the photo. blur_px: the camera's blur (sigma, px); 1.1
    makes dots ~3 px across, as in the real photos of ../shared/data/ir-lidar-pattern."""
    rays = np.asarray(rays, dtype=np.float64)
    floor = Surface(np.zeros(3), [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], name=surface_name)
    height = rng.uniform(0.55, 0.85)
    tilt = rng.uniform(-0.25, 0.25, 2) * height
    T_wp = look_at(
        [0, 0, height], [tilt[0], tilt[1], 0.0], up=(0, 1, 0), roll=rng.uniform(-0.3, 0.3)
    )
    off = rng.uniform(-0.08, 0.08, 2)
    T_wv = look_at(
        [off[0], off[1], height + 0.02], [tilt[0] + off[0], tilt[1] + off[1], 0.0], up=(0, 1, 0)
    )
    sensor = render.Sensor(exposure_s=exposure_s, psf_sigma_px=blur_px)
    emitter = render.Emitter()
    preset = render.surface_preset(surface_name)
    vis = visible_dots(_Rays(rays), T_wp, floor, T_wv, camera, margin_px=-4)
    share = np.asarray(phase_brightness, dtype=np.float64)[pg.lattice_index()[vis.ids, 2] % 4]
    vis = vis.subset(share > 0)
    share = share[share > 0]
    e = render.dot_electrons(vis, floor, preset, T_wp, T_wv, camera, sensor, emitter)
    e = e * share * emissions
    cov = render.dot_covariances(vis, floor, T_wp, T_wv, camera, sensor, emitter)
    img_e, truths = render.render_spots(camera, [render.Spots(vis.pixels, cov, e)])
    amb = render.ambient_electrons(camera, sensor, T_wv, floor, preset)
    image = render.expose(img_e + amb, sensor, rng, truths).image
    inside = camera.in_image(vis.pixels)
    truth = PhotoTruth(vis.ids[inside], truths[0].centroid[inside], T_wp, T_wv)
    return image, truth
