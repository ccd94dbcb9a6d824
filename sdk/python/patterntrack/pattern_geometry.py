"""Parametric geometry of the LiDAR dot lattice: parameters -> plane points -> unit rays.

One place for the pattern's geometry, used by the pattern generator
(``patterns/generate_iphone_lidar.py``), the pattern calibrator
(``patterntrack calibrate pattern``) and the simulator's emitter model.

The lattice (nine 4 x 16 minigrids, 576 dots) in "pitch units" on an image plane
in front of the emitter (x right, y down), for minigrid (mx, my) in {-1, 0, 1}^2,
row r in 0..15 and column c in 0..3::

    x = (x0 + step_x * mx + c + 0.5 [r even]) * dx
    y = (y0 + step_y * my + 0.5 r) * dy

Each minigrid is then turned by ``turns_rad[k]`` about its own centre (the mean
of its 64 dots), positive from +x towards +y (clockwise as seen from the emitter).
The orthographic sphere map ``X = s x, Y = s y, Z = sqrt(1 - X^2 - Y^2)`` gives
the unit ray in the emitter frame (x right, y down, z forward), s = sphere_scale.
Optional per-dot corrections (mrad, in each ray's tangent basis, see
``tangent_basis``) turn the rays to the measured ones.

Gap sizes: the horizontal gap between minigrids is ``step_x - 4`` dx (beyond the
0.5 dx of the interleaved columns), the vertical one ``step_y - 8`` dy (beyond the
0.5 dy row pitch).

Dot order ("lattice order") everywhere: my, mx, row, col, each ascending.
Phases: phase k (0..3) is the 144 dots of rows r with r % 4 == k of every minigrid.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

__all__ = [
    "FORMAT",
    "MINIGRIDS",
    "ROWS",
    "COLS",
    "LatticeGeometry",
    "lattice_index",
    "minigrid_slot",
    "plane_points",
    "sphere_rays",
    "tangent_basis",
    "apply_corrections",
    "tangent_offsets_mrad",
    "angular_rms_mrad",
    "gnomonic",
    "phase_of_rows",
    "phase_name",
    "phase_entries",
    "build_model_file",
    "geometry_from_parameters",
]

FORMAT = "patterntrack-pattern/2"
MINIGRIDS = (-1, 0, 1)
ROWS = 16
COLS = 4
N_MINIGRIDS = len(MINIGRIDS) ** 2


@dataclass(frozen=True)
class LatticeGeometry:
    """The lattice's parameters (pitch units unless stated; see module docstring).

    turns_rad: nine minigrid turns (rad), in minigrid_slot order (my, then mx)."""

    dx: float = 1.0
    dy: float = 0.62
    x0: float = -1.65
    y0: float = -4.0
    step_x: float = 4.26
    step_y: float = 8.3
    sphere_scale: float = 0.0635
    turns_rad: tuple[float, ...] = field(default=(0.0,) * N_MINIGRIDS)

    def __post_init__(self) -> None:
        if len(self.turns_rad) != N_MINIGRIDS:
            raise ValueError(f"turns_rad needs {N_MINIGRIDS} values, got {len(self.turns_rad)}")

    def with_(self, **kw) -> LatticeGeometry:
        return replace(self, **kw)

    def plane(self) -> np.ndarray:
        return plane_points(self)

    def rays(self) -> np.ndarray:
        return sphere_rays(plane_points(self), self.sphere_scale)


def lattice_index() -> np.ndarray:
    """(576, 4) int: (mx, my, row, col) of every dot in lattice order."""
    return np.array(
        [
            (mx, my, r, c)
            for my in MINIGRIDS
            for mx in MINIGRIDS
            for r in range(ROWS)
            for c in range(COLS)
        ],
        dtype=int,
    )


def minigrid_slot(mx, my) -> np.ndarray:
    """Index 0..8 of minigrid (mx, my) in turns_rad (my-major)."""
    return (np.asarray(my) + 1) * 3 + (np.asarray(mx) + 1)


def plane_points(g: LatticeGeometry, index: np.ndarray | None = None) -> np.ndarray:
    """(N, 2) plane points (pitch units) of the dots `index` ((N, 4) mx, my, row, col;
    default: the whole lattice in lattice order)."""
    idx = lattice_index() if index is None else np.asarray(index, dtype=int)
    mx, my, r, c = idx.T
    x = (g.x0 + g.step_x * mx + c + 0.5 * (r % 2 == 0)) * g.dx
    y = (g.y0 + g.step_y * my + 0.5 * r) * g.dy
    # minigrid centre: mean over c = 0..3 (1.5) and the row stagger (+0.25); rows 0..15 (7.5)
    cx = (g.x0 + g.step_x * mx + 1.75) * g.dx
    cy = (g.y0 + g.step_y * my + 3.75) * g.dy
    th = np.asarray(g.turns_rad, dtype=np.float64)[minigrid_slot(mx, my)]
    co, si = np.cos(th), np.sin(th)
    ux, uy = x - cx, y - cy
    return np.column_stack([cx + co * ux - si * uy, cy + si * ux + co * uy])


def sphere_rays(plane: np.ndarray, sphere_scale: float) -> np.ndarray:
    """Orthographic sphere map of (N, 2) plane points to (N, 3) unit rays."""
    p = np.asarray(plane, dtype=np.float64) * sphere_scale
    z2 = 1.0 - (p**2).sum(axis=1)
    if np.any(z2 <= 0):
        raise ValueError("plane point outside the unit sphere map (sphere_scale too large)")
    return np.column_stack([p, np.sqrt(z2)])


def tangent_basis(rays: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-ray tangent directions (e_x, e_y), each (N, 3): e_x = normalise(y_axis x r)
    (towards +x), e_y = r x e_x (towards +y). At r = z they are the x and y axes."""
    r = np.asarray(rays, dtype=np.float64)
    ex = np.cross(np.array([0.0, 1.0, 0.0]), r)
    ex /= np.linalg.norm(ex, axis=1, keepdims=True)
    ey = np.cross(r, ex)
    return ex, ey


def apply_corrections(rays: np.ndarray, corrections_mrad: np.ndarray) -> np.ndarray:
    """Turn each unit ray by its (dx, dy) correction (mrad along e_x, e_y): the
    exponential map on the sphere, so the angle between old and new ray is |d|."""
    r = np.asarray(rays, dtype=np.float64)
    d = np.asarray(corrections_mrad, dtype=np.float64) * 1e-3
    ex, ey = tangent_basis(r)
    ang = np.linalg.norm(d, axis=1)
    t = d[:, :1] * ex + d[:, 1:] * ey
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.where(ang[:, None] > 0, t / ang[:, None], 0.0)
    out = r * np.cos(ang)[:, None] + u * np.sin(ang)[:, None]
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def tangent_offsets_mrad(rays: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """(N, 2) offsets (mrad, along the reference rays' e_x, e_y) that turn
    `reference` onto `rays` (the inverse of apply_corrections)."""
    ref = np.asarray(reference, dtype=np.float64)
    r = np.asarray(rays, dtype=np.float64)
    ex, ey = tangent_basis(ref)
    c = np.clip((r * ref).sum(axis=1), -1.0, 1.0)
    ang = np.arccos(c)
    tx, ty = (r * ex).sum(axis=1), (r * ey).sum(axis=1)
    s = np.hypot(tx, ty)
    with np.errstate(invalid="ignore", divide="ignore"):
        k = np.where(s > 0, ang / s, 1.0)
    return np.column_stack([tx * k, ty * k]) * 1e3


def angular_rms_mrad(a: np.ndarray, b: np.ndarray) -> float:
    """RMS angle (mrad) between corresponding unit rays of a and b."""
    c = np.clip((np.asarray(a) * np.asarray(b)).sum(axis=1), -1.0, 1.0)
    return float(np.sqrt(np.mean(np.arccos(c) ** 2)) * 1e3)


def gnomonic(rays: np.ndarray) -> np.ndarray:
    """(N, 2) tangent-plane coordinates (X / Z, Y / Z) of emitter rays: a plane
    surface seen by a pinhole camera maps them to undistorted pixels by a homography."""
    r = np.asarray(rays, dtype=np.float64)
    return r[:, :2] / r[:, 2:3]


def phase_of_rows(row) -> np.ndarray:
    """Phase index 0..3 of lattice rows."""
    return np.asarray(row) % 4


def phase_name(k: int) -> str:
    return "rows-" + "-".join(str(k + 4 * i) for i in range(4))


_WINDING = (
    "top-left, top-right, bottom-right, bottom-left "
    "(clockwise as seen from the emitter, x right, y down)"
)


def phase_entries() -> list[dict]:
    """The model file's "phases": the four emission phases, then "all" (the lattice).

    A phase lists its lattice ids (lattice order) and its unit squares: corners
    TL, TR, BR, BL on consecutive rows of the phase in one minigrid, as indices
    into the phase's lattice_ids. "all" holds every square re-indexed to lattice ids."""
    idx = lattice_index()
    where = {tuple(k): i for i, k in enumerate(idx.tolist())}
    phases, union = [], []
    for k in range(4):
        rows = [k + 4 * i for i in range(4)]
        ids = [i for i, (_, _, r, _) in enumerate(idx.tolist()) if r % 4 == k]
        pos = {lid: n for n, lid in enumerate(ids)}
        squares = []
        for my in MINIGRIDS:
            for mx in MINIGRIDS:
                for top, bottom in zip(rows[:-1], rows[1:]):
                    for c in range(COLS - 1):
                        corners = [
                            (mx, my, top, c),
                            (mx, my, top, c + 1),
                            (mx, my, bottom, c + 1),
                            (mx, my, bottom, c),
                        ]
                        lids = [where[q] for q in corners]
                        squares.append([pos[q] for q in lids])
                        union.append(lids)
        phases.append(
            {
                "name": phase_name(k),
                "index": k,
                "rows": rows,
                "lattice_ids": ids,
                "grid_shape": [4, 4],
                "squares_winding": _WINDING,
                "squares": squares,
            }
        )
    phases.append(
        {
            "name": "all",
            "index": None,
            "lattice_ids": list(range(len(idx))),
            "squares_winding": _WINDING,
            "squares": union,
        }
    )
    return phases


def build_model_file(
    g: LatticeGeometry,
    *,
    name: str,
    description: str,
    provenance: dict,
    parameters: dict,
    corrections_mrad: np.ndarray | None = None,
    default_phase: str = "rows-2-6-10-14",
) -> dict:
    """The JSON object of a pattern model file (format patterntrack-pattern/2).

    `parameters`: name -> {"value", "sigma", "unit", "determined_by", "note"}, as
    documented in patterns/README.md. `corrections_mrad` (576, 2) or None: per-dot
    ray corrections; each dot's "ray" is the final ray (corrections applied)."""
    idx = lattice_index()
    plane = plane_points(g)
    rays = sphere_rays(plane, g.sphere_scale)
    if corrections_mrad is not None:
        corrections_mrad = np.asarray(corrections_mrad, dtype=np.float64).reshape(len(idx), 2)
        rays = apply_corrections(rays, corrections_mrad)
    lattice = []
    for i, (mx, my, r, c) in enumerate(idx.tolist()):
        dot = {
            "id": i,
            "minigrid": [mx, my],
            "row": r,
            "col": c,
            "phase": r % 4,
            "plane": [round(float(v), 12) for v in plane[i]],
            "ray": [round(float(v), 15) for v in rays[i]],
        }
        if corrections_mrad is not None:
            dot["correction_mrad"] = [round(float(v), 6) for v in corrections_mrad[i]]
        lattice.append(dot)
    return {
        "format": FORMAT,
        "name": name,
        "description": description,
        "frame": "emitter frame: x right, y down, z forward; rays are unit vectors",
        "provenance": provenance,
        "parameters": parameters,
        "lattice": lattice,
        "phases": phase_entries(),
        "default_phase": default_phase,
    }


def geometry_from_parameters(parameters: dict) -> LatticeGeometry:
    """LatticeGeometry from a model file's "parameters" object (values only)."""

    def v(key):
        return parameters[key]["value"]

    return LatticeGeometry(
        dx=v("dx"),
        dy=v("dy"),
        x0=v("x0"),
        y0=v("y0"),
        step_x=v("minigrid_step_x"),
        step_y=v("minigrid_step_y"),
        sphere_scale=v("sphere_scale"),
        turns_rad=tuple(float(t) * 1e-3 for t in v("minigrid_turns_mrad")),
    )
