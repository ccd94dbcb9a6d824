"""The real emitter's geometry as it differs from the SDK's pattern model.

``real_emitter_rays(model, rng, structured_rms_mrad, random_rms_mrad)`` returns the
unit rays (emitter frame) a real emitter sends for the dots of ``model``: the
model's rays turned by a structured error shared by each minigrid (a small turn of
the minigrid about its own centre and a shift of the minigrid, as the measured
gap sizes and minigrid turns make it) scaled to ``structured_rms_mrad`` RMS over
the dots, plus an independent error per dot of ``random_rms_mrad`` RMS. Every
figure from it is a simulator figure.
"""

from __future__ import annotations

import numpy as np


def _tangent_basis(rays: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    e1 = np.cross(rays, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    return e1, np.cross(rays, e1)


def real_emitter_rays(
    model,
    rng: np.random.Generator,
    structured_rms_mrad: float = 1.5,
    random_rms_mrad: float = 0.5,
) -> np.ndarray:
    """(model.size(), 3) unit rays of an emitter `structured_rms_mrad` (minigrid
    turns and shifts) plus `random_rms_mrad` (per dot) RMS away from `model`."""
    rays = np.asarray(model.rays, dtype=np.float64)
    grid = np.asarray(model.grid_index)  # lattice id, minigrid x, minigrid y, row, column
    e1, e2 = _tangent_basis(rays)
    offset = np.zeros((len(rays), 2))
    minigrids = sorted({(int(x), int(y)) for x, y in grid[:, 1:3]})
    for mg in minigrids:
        sel = (grid[:, 1] == mg[0]) & (grid[:, 2] == mg[1])
        centre = rays[sel].mean(axis=0)
        # A turn about the minigrid's centre moves each dot across its radius from it.
        rel = rays[sel] - centre
        turn = rng.normal(0.0, 1.0)
        across = np.cross(centre / np.linalg.norm(centre), rel) * turn
        # A shift of the minigrid (its gaps to the others change), in the same units.
        shift = rng.normal(0.0, 1.0, 2) * np.sqrt(np.mean(np.sum(across**2, axis=1)))
        offset[sel, 0] = np.einsum("ij,ij->i", across, e1[sel]) + shift[0]
        offset[sel, 1] = np.einsum("ij,ij->i", across, e2[sel]) + shift[1]
    rms = np.sqrt(np.mean(np.sum(offset**2, axis=1)))
    if rms > 0:
        offset *= structured_rms_mrad * 1e-3 / rms
    offset += rng.normal(0.0, random_rms_mrad * 1e-3 / np.sqrt(2), offset.shape)
    out = rays + offset[:, :1] * e1 + offset[:, 1:] * e2
    return out / np.linalg.norm(out, axis=1, keepdims=True)
