"""One frame's observed dots: what the module would send for a scene at given poses.

Per frame: cast every emitter ray onto the layout; keep the dots the viewer sees
(line of sight clear, in front of the surface, inside the image); hide one
side behind the scene's straight edge, if any; drop dots by dimness; lift each
kept dot to 3D as a plain per-dot depth lookup does (its noisy centroid's ray
times its range plus noise, sigma = a + b * range, independent per dot; next to
a depth step the lookup mixes the two sides or finds no depth); add stray
points over and around the pattern.

Brightness (relative): a dot's reflected power reaching the camera scales as
albedo * cos(view angle) / range^2 (all of a narrow beam lands on the surface,
so the projector's distance cancels), times vignetting cos^4 of the field
angle, the dot's own power and the emitter's; its peak is spread when the spot
is larger than the blur (grazing light, a far projector seen from close).
Detected when log(brightness / threshold) plus a 0.35 log-normal flicker is
positive; dim dots also get noisier centroids.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .scene import CX, CY, FX, FY, HEIGHT, WIDTH, Scene

# Relative brightness of a white (0.85) surface facing the camera at 1 m:
# about 150 times the mean detection threshold.
BRIGHTNESS_SCALE = 200.0
FLICKER = 0.35  # log-normal spread of the detection margin
DOT_DIVERGENCE_RAD = 1.5e-3
BLUR_PX = 1.5
DEPTH_STEP_M = 0.03  # a depth lookup this close to a step of this size may mix
DEPTH_CELL_PX = 2.5  # depth-map cell seen in the IR image (256 x 192 onto 640 x 360)
# Dots within this margin (pixels) of the border are cut off (the detector needs
# the whole spot).
BORDER_PX = 2.0


@dataclass
class Frame:
    points: np.ndarray  # (M, 3) viewer frame, metres, shuffled
    ids: np.ndarray  # (M,) model dot id, -1 for strays
    dots: int  # pattern dots among the points
    R_viewer_projector: np.ndarray
    t_viewer_projector: np.ndarray


def _rotate_small(v: np.ndarray, w: np.ndarray) -> np.ndarray:
    """v (N, 3) rotated by the small rotation vectors w (N, 3), to first order, renormalised."""
    out = v + np.cross(w, v)
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def _pixels(R_wv, t_wv, P):
    """Viewer-frame points and pixels of world points P (M, 3)."""
    pc = (P - t_wv) @ R_wv
    with np.errstate(divide="ignore", invalid="ignore"):
        u = FX * pc[:, 0] / pc[:, 2] + CX
        v = FY * pc[:, 1] / pc[:, 2] + CY
    return pc, np.column_stack([u, v])


def _rays_of_pixels(px: np.ndarray) -> np.ndarray:
    d = np.column_stack([(px[:, 0] - CX) / FX, (px[:, 1] - CY) / FY, np.ones(len(px))])
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _inside(px: np.ndarray, margin: float) -> np.ndarray:
    return (
        (px[:, 0] >= margin - 0.5)
        & (px[:, 0] < WIDTH - 0.5 - margin)
        & (px[:, 1] >= margin - 0.5)
        & (px[:, 1] < HEIGHT - 0.5 - margin)
    )


def _edge_hides(edge, coords: np.ndarray, threshold: float) -> np.ndarray:
    return coords @ edge.direction > threshold


def edge_threshold(edge, coords: np.ndarray) -> float:
    """Threshold along the edge's direction that hides edge.fraction of coords."""
    if len(coords) == 0:
        return np.inf
    return float(np.quantile(coords @ edge.direction, 1.0 - edge.fraction))


def observe(
    scene: Scene,
    rays_model: np.ndarray,
    R_wv: np.ndarray,
    t_wv: np.ndarray,
    R_wp: np.ndarray,
    t_wp: np.ndarray,
    rng: np.random.Generator,
    edge_state: dict,
) -> Frame:
    """The frame seen from viewer pose (R_wv, t_wv) of the pattern from (R_wp, t_wp).
    edge_state keeps the edge's threshold across the frames of a sequence (an edge
    fixed to its side of the scene); pass a fresh dict for a single frame."""
    lay = scene.layout
    rays_e = _rotate_small(rays_model, scene.ray_error)
    dirs = rays_e @ R_wp.T
    dist, patch = lay.cast(t_wp, dirs)
    lit = np.isfinite(dist)
    ids = np.nonzero(lit)[0]
    P = t_wp + dist[lit, None] * dirs[lit]
    patch = patch[lit]
    # Line of sight from the viewer: the first surface it meets must be the dot's.
    to_p = P - t_wv
    rng_v = np.linalg.norm(to_p, axis=1)
    view_dirs = to_p / rng_v[:, None]
    d_back, p_back = lay.cast(t_wv, view_dirs)
    seen = (p_back == patch) & (np.abs(d_back - rng_v) < 1e-3 + 1e-4 * rng_v)
    pc, px = _pixels(R_wv, t_wv, P)
    seen &= (pc[:, 2] > 0.05) & _inside(px, BORDER_PX)
    ids, P, patch, pc, px, rng_v, view_dirs = (
        a[seen] for a in (ids, P, patch, pc, px, rng_v, view_dirs)
    )
    # The scene's straight edge.
    if scene.edge is not None and len(ids):
        e = scene.edge
        if e.near == "viewer":
            coords = pc[:, :2] / pc[:, 2:3]
        else:
            coords = rays_model[ids, :2] / rays_model[ids, 2:3]
        if "threshold" not in edge_state:
            edge_state["threshold"] = edge_threshold(e, coords)
        keep = ~_edge_hides(e, coords, edge_state["threshold"])
        ids, P, patch, pc, px, rng_v, view_dirs = (
            a[keep] for a in (ids, P, patch, pc, px, rng_v, view_dirs)
        )
    # Dimness.
    normals = np.array([p.normal for p in lay.patches])[patch]
    albedo = np.array([p.albedo for p in lay.patches])[patch]
    cos_view = np.clip(-(view_dirs * normals).sum(axis=1), 0.0, 1.0)
    inc_dirs = dirs[ids]
    cos_inc = np.clip(-(inc_dirs * normals).sum(axis=1), 1e-3, 1.0)
    d_proj = np.linalg.norm(P - t_wp, axis=1)
    field = pc[:, 2] / np.maximum(rng_v, 1e-9)
    spot_px = FX * DOT_DIVERGENCE_RAD * d_proj / rng_v * cos_view / cos_inc
    spread = np.maximum(1.0, spot_px / BLUR_PX)
    brightness = (
        BRIGHTNESS_SCALE
        * scene.emitter_power
        * scene.dot_power[ids]
        * albedo
        * cos_view
        / rng_v**2
        * field**4
        / spread
    )
    margin = brightness / scene.threshold
    with np.errstate(divide="ignore"):
        detected = np.log(margin) + rng.normal(0.0, FLICKER, len(ids)) > 0.0
    ids, P, patch, px, rng_v, margin = (a[detected] for a in (ids, P, patch, px, rng_v, margin))
    # Centroids and the depth lookup.
    k = len(ids)
    sigma_px = scene.centroid_sigma_px * np.maximum(1.0, np.sqrt(3.0 / np.maximum(margin, 1e-3)))
    px_n = px + rng.normal(0.0, 1.0, (k, 2)) * sigma_px[:, None]
    rays_n = _rays_of_pixels(px_n)
    rng_n = _depth_lookup(scene, R_wv, t_wv, px, patch, rng_v, rng)
    found = np.isfinite(rng_n)
    ids, rays_n, rng_n = ids[found], rays_n[found], rng_n[found]
    sigma_d = scene.depth_sigma_m + scene.depth_sigma_rel * rng_n
    pts = rays_n * (rng_n + rng.normal(0.0, 1.0, len(ids)) * sigma_d)[:, None]
    all_ids = ids.astype(np.int64)
    strays = _strays(scene, R_wv, t_wv, px[found], rng)
    if len(strays):
        pts = np.vstack([pts, strays])
        all_ids = np.concatenate([all_ids, -np.ones(len(strays), dtype=np.int64)])
    order = rng.permutation(len(all_ids))
    R_vp = R_wv.T @ R_wp
    t_vp = R_wv.T @ (t_wp - t_wv)
    return Frame(pts[order], all_ids[order], len(ids), R_vp, t_vp)


def _depth_lookup(scene, R_wv, t_wv, px, patch, rng_v, rng) -> np.ndarray:
    """Range of each dot as a depth lookup at its pixel gives it: true range, except
    next to a depth step (another surface, or none, within a depth cell), where half
    the lookups mix the two sides and a missing side leaves no depth (NaN)."""
    out = rng_v.copy()
    if len(px) == 0:
        return out
    h = 0.5 * DEPTH_CELL_PX
    offsets = np.array([[h, 0.0], [-h, 0.0], [0.0, h], [0.0, -h]])
    worst = np.zeros(len(px))
    other = rng_v.copy()
    for off in offsets:
        d = _rays_of_pixels(px + off) @ R_wv.T
        dist, _ = scene.layout.cast(t_wv, d)
        gap = np.where(np.isfinite(dist), np.abs(dist - rng_v), np.inf)
        bigger = gap > worst
        worst[bigger] = gap[bigger]
        other[bigger] = dist[bigger]
    step = worst > DEPTH_STEP_M
    mixed = step & (rng.uniform(size=len(px)) < 0.5)
    lam = rng.uniform(size=len(px))
    with np.errstate(invalid="ignore"):
        out[mixed] = np.where(
            np.isfinite(other[mixed]),
            lam[mixed] * rng_v[mixed] + (1 - lam[mixed]) * other[mixed],
            np.nan,
        )
    return out


def _strays(scene, R_wv, t_wv, px_dots, rng) -> np.ndarray:
    """0..max_strays points over and around the pattern (the dots' pixel box grown by a
    quarter on each side): on the surface seen there, 30 % at a wrong depth."""
    count = int(rng.integers(0, scene.max_strays + 1))
    if count == 0 or len(px_dots) == 0:
        return np.empty((0, 3))
    lo, hi = px_dots.min(axis=0), px_dots.max(axis=0)
    grow = 0.25 * (hi - lo) + 10.0
    lo = np.maximum(lo - grow, 0.0)
    hi = np.minimum(hi + grow, [WIDTH - 1.0, HEIGHT - 1.0])
    px = rng.uniform(lo, hi, (count, 2))
    rays = _rays_of_pixels(px)
    dist, _ = scene.layout.cast(t_wv, rays @ R_wv.T)
    ok = np.isfinite(dist)
    r = dist[ok]
    wrong = rng.uniform(size=r.size) < 0.3
    r = np.where(wrong, r * rng.uniform(0.7, 1.3, r.size), r)
    r = r + rng.normal(0.0, 1.0, r.size) * (scene.depth_sigma_m + scene.depth_sigma_rel * r)
    return rays[ok] * r[:, None]
