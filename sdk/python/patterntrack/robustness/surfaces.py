"""Finite planar patches, ray casting against them, and the scene layouts.

World frame: z up, metres. Every layout puts its main surface through the
origin with outward normal `main_normal`; the pattern is aimed near the origin.
A patch is a rectangle: centre c, orthonormal in-plane axes a and b, half sizes
ha and hb; its normal is a x b and only its front (the normal's side) reflects.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Patch:
    centre: np.ndarray
    a: np.ndarray
    b: np.ndarray
    ha: float
    hb: float
    albedo: float  # diffuse reflectance at 940 nm, 0..1

    @property
    def normal(self) -> np.ndarray:
        return np.cross(self.a, self.b)

    def hit_distance(self, origin: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        """Distance along each unit direction (M, 3) from origin to the patch's front
        face; inf where the ray misses it or meets its back."""
        n = self.normal
        den = dirs @ n
        with np.errstate(divide="ignore", invalid="ignore"):  # rays parallel to the patch
            s = ((self.centre - origin) @ n) / den
            p = origin + s[:, None] * dirs - self.centre
            inside = (np.abs(p @ self.a) <= self.ha) & (np.abs(p @ self.b) <= self.hb)
        front = den < 0.0
        return np.where(inside & front & (s > 1e-6), s, np.inf)


@dataclass(frozen=True)
class Layout:
    name: str  # "plane", "corner", "table-edge" or "box"
    patches: tuple[Patch, ...]
    main_normal: np.ndarray  # unit normal of the surface the pattern is aimed at

    def cast(self, origin: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """First hit of each ray: (distance (M,), patch index (M,), -1 and inf on a miss)."""
        dist = np.full(len(dirs), np.inf)
        idx = np.full(len(dirs), -1, dtype=np.int64)
        for k, patch in enumerate(self.patches):
            s = patch.hit_distance(origin, dirs)
            closer = s < dist
            dist[closer] = s[closer]
            idx[closer] = k
        return dist, idx


def _patch(centre, a, b, ha, hb, albedo) -> Patch:
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    return Patch(
        np.asarray(centre, dtype=np.float64),
        a / np.linalg.norm(a),
        b / np.linalg.norm(b),
        float(ha),
        float(hb),
        float(albedo),
    )


def plane(albedo: float) -> Layout:
    """One large surface (a wall, a floor, a table top) facing +z."""
    return Layout(
        "plane",
        (_patch([0, 0, 0], [1, 0, 0], [0, 1, 0], 4.0, 4.0, albedo),),
        np.array([0.0, 0.0, 1.0]),
    )


def corner(albedo: float, albedo_wall: float, offset: float) -> Layout:
    """A floor (z = 0, y < offset) meeting a wall (y = offset, facing -y)."""
    floor = _patch([0, offset - 4.0, 0], [1, 0, 0], [0, 1, 0], 4.0, 4.0, albedo)
    wall = _patch([0, offset, 2.0], [1, 0, 0], [0, 0, 1], 4.0, 2.0, albedo_wall)
    return Layout("corner", (floor, wall), np.array([0.0, 0.0, 1.0]))


def table_edge(albedo: float, albedo_floor: float, offset: float, height: float) -> Layout:
    """A table top (z = 0, y < offset) ending at an edge, its front face, and the
    floor `height` below reaching beyond the edge."""
    top = _patch([0, offset - 1.0, 0], [1, 0, 0], [0, 1, 0], 2.0, 1.0, albedo)
    front = _patch([0, offset, -height / 2], [-1, 0, 0], [0, 0, 1], 2.0, height / 2, albedo)
    floor = _patch([0, 0, -height], [1, 0, 0], [0, 1, 0], 5.0, 5.0, albedo_floor)
    return Layout("table-edge", (top, front, floor), np.array([0.0, 0.0, 1.0]))


def box(albedo_floor: float, albedo_box: float, centre_xy, size, height: float) -> Layout:
    """A floor (z = 0) with a box (furniture) standing on it: top and four sides."""
    cx, cy = centre_xy
    hx, hy = size[0] / 2, size[1] / 2
    h2 = height / 2
    floor = _patch([0, 0, 0], [1, 0, 0], [0, 1, 0], 5.0, 5.0, albedo_floor)
    top = _patch([cx, cy, height], [1, 0, 0], [0, 1, 0], hx, hy, albedo_box)
    sides = (
        _patch([cx + hx, cy, h2], [0, 1, 0], [0, 0, 1], hy, h2, albedo_box),
        _patch([cx - hx, cy, h2], [0, -1, 0], [0, 0, 1], hy, h2, albedo_box),
        _patch([cx, cy + hy, h2], [-1, 0, 0], [0, 0, 1], hx, h2, albedo_box),
        _patch([cx, cy - hy, h2], [1, 0, 0], [0, 0, 1], hx, h2, albedo_box),
    )
    return Layout("box", (floor, top, *sides), np.array([0.0, 0.0, 1.0]))
