"""One robustness scene: layout, materials, viewer and projector placement, noise.

Ranges (all uniform unless said; broader than the paper's grid of six surfaces,
viewer at 30/60/90 deg and 0.5/1/1.5 m):
- layout: one plane (50 %), a floor-wall corner, a table edge with the floor
  0.45-0.8 m below, a box (furniture) on the floor (each about 17 %);
- materials: six 940 nm reflectances from white paint (0.85) to black plastic
  (0.05), each +-20 % per scene; the second surface of a layout draws its own;
- viewer: 0.4-1.8 m from the aim point, 25-90 deg above the main surface, any
  azimuth (corners: from the open side), roll -30..30 deg, aimed up to ~0.4 of
  0.15 of its half field rms away from the pattern's centre, so the border cuts many
  patterns;
- projector: 0.4-1.6 m off the main surface, up to 1.3 m to the side of the
  viewer's footprint, aimed within ~0.12 m of the aim point, any roll;
- noise: depth sigma 2-4.5 mm + 0.3-0.55 % of range along the viewing ray,
  centroid sigma 0.2-0.45 px, per-dot emitter ray error 0.15 mrad rms;
- brightness: emitter power 0.7-1.3, detection threshold 0.8-1.5 (ambient);
- a straight occluding edge on 30 % of scenes (half near the viewer, half near
  the projector) hiding 5-60 % of the dots; 0-5 stray points per frame.

Poses are (R, t) with x_world = R x_frame + t; camera and emitter frames are x
right, y down, z forward. World z is up.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import surfaces

MATERIALS = {
    "white-paint": 0.85,
    "light-wood": 0.55,
    "concrete": 0.35,
    "grey-carpet": 0.22,
    "dark-fabric": 0.09,
    "black-plastic": 0.05,
}

# Viewer camera: 640 x 360 pixels, pinhole (the module's IR camera class).
WIDTH, HEIGHT = 640, 360
FX = FY = 635.0
CX, CY = (WIDTH - 1) / 2, (HEIGHT - 1) / 2


def look_at(eye: np.ndarray, target: np.ndarray, roll: float) -> np.ndarray:
    """Rotation (world <- camera) of a camera at eye looking at target, rolled about
    its optical axis by `roll` radians."""
    z = target - eye
    z = z / np.linalg.norm(z)
    up = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.95 else np.array([0.0, 1.0, 0.0])
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.column_stack([x, y, z])
    c, s = np.cos(roll), np.sin(roll)
    return R @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class Edge:
    """A straight occluding edge: dots whose coordinate along `direction` exceeds
    `threshold` are hidden. Near the viewer the coordinate is the normalised image
    point, near the projector the emitter's gnomonic point."""

    near: str  # "viewer" or "projector"
    direction: np.ndarray  # (2,) unit
    fraction: float  # share of the pattern's visible dots it hides when first placed


@dataclass(frozen=True)
class Scene:
    layout: surfaces.Layout
    materials: tuple[str, ...]
    R_world_viewer: np.ndarray
    t_world_viewer: np.ndarray
    R_world_projector: np.ndarray
    t_world_projector: np.ndarray
    depth_sigma_m: float
    depth_sigma_rel: float
    centroid_sigma_px: float
    ray_error: np.ndarray  # (N, 3) per-dot tilt of the emitter rays, radians (emitter frame)
    dot_power: np.ndarray  # (N,) relative power of each dot
    emitter_power: float
    threshold: float
    edge: Edge | None
    max_strays: int

    def describe(self) -> str:
        return f"{self.layout.name}/{'+'.join(self.materials)}"


def _albedo(rng: np.random.Generator) -> tuple[str, float]:
    name = list(MATERIALS)[int(rng.integers(len(MATERIALS)))]
    return name, MATERIALS[name] * rng.uniform(0.8, 1.2)


def _layout(rng: np.random.Generator):
    m1, a1 = _albedo(rng)
    u = rng.uniform()
    if u < 0.5:
        return surfaces.plane(a1), (m1,)
    m2, a2 = _albedo(rng)
    if u < 0.67:
        return surfaces.corner(a1, a2, rng.uniform(0.05, 0.45)), (m1, m2)
    if u < 0.84:
        return surfaces.table_edge(a1, a2, rng.uniform(-0.3, 0.3), rng.uniform(0.45, 0.8)), (m1, m2)
    xy = rng.uniform(-0.35, 0.35, 2)
    size = rng.uniform(0.3, 0.9, 2)
    return surfaces.box(a1, a2, xy, size, rng.uniform(0.2, 0.6)), (m1, m2)


def draw_scene(rng: np.random.Generator, n_dots: int) -> Scene:
    """A scene for a pattern of n_dots dots."""
    layout, materials = _layout(rng)
    n = layout.main_normal
    on_open_side = layout.name == "corner"
    aim = np.concatenate([rng.normal(0.0, 0.1, 2), [0.0]])  # the pattern's aim point
    # Viewer: distance and elevation above the main surface, azimuth about its normal.
    dist = rng.uniform(0.4, 1.8)
    elev = np.radians(rng.uniform(25.0, 90.0))
    az = (
        rng.uniform(np.radians(-160), np.radians(-20))
        if on_open_side
        else rng.uniform(0, 2 * np.pi)
    )
    horiz = np.array([np.cos(az), np.sin(az), 0.0])
    eye = aim + dist * (np.cos(elev) * horiz + np.sin(elev) * n)
    # Look somewhat off the pattern's centre: 0.15 of the half field rms.
    half_field = dist * np.tan(np.radians(26.0))
    look = aim + np.concatenate([rng.normal(0.0, 0.15 * half_field, 2), [0.0]])
    R_wv = look_at(eye, look, np.radians(rng.uniform(-30.0, 30.0)))
    # Projector: height off the main surface, to the side of the viewer's footprint.
    footprint = eye - (eye @ n) * n
    side = rng.uniform(0.0, 1.3)
    phi = rng.uniform(0, 2 * np.pi)
    proj = footprint + side * np.array([np.cos(phi), np.sin(phi), 0.0])
    if on_open_side:  # stay in front of the wall
        proj[1] = min(proj[1], -0.1)
    proj = proj - (proj @ n) * n + rng.uniform(0.4, 1.6) * n
    target = aim + np.concatenate([rng.normal(0.0, 0.07, 2), [0.0]])
    R_wp = look_at(proj, target, rng.uniform(0, 2 * np.pi))
    edge = None
    if rng.uniform() < 0.3:
        a = rng.uniform(0, 2 * np.pi)
        edge = Edge(
            "viewer" if rng.uniform() < 0.5 else "projector",
            np.array([np.cos(a), np.sin(a)]),
            rng.uniform(0.05, 0.6),
        )
    return Scene(
        layout=layout,
        materials=materials,
        R_world_viewer=R_wv,
        t_world_viewer=eye,
        R_world_projector=R_wp,
        t_world_projector=proj,
        depth_sigma_m=rng.uniform(0.002, 0.0045),
        depth_sigma_rel=rng.uniform(0.003, 0.0055),
        centroid_sigma_px=rng.uniform(0.2, 0.45),
        ray_error=rng.normal(0.0, 0.15e-3 / np.sqrt(2), (n_dots, 3)),
        dot_power=np.exp(rng.normal(0.0, 0.2, n_dots)),
        emitter_power=rng.uniform(0.7, 1.3),
        threshold=rng.uniform(0.8, 1.5),
        edge=edge,
        max_strays=5,
    )
