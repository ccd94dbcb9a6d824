"""A simulated emitter whose dot geometry differs from the SDK's pattern model.

A real emitter is not the model the SDK ships: fitted to real photos, the published
model is ~1.4 mrad RMS off, mostly in a structured way (the minigrid gap sizes and a
small turn of every minigrid about its own centre) with a smaller per-dot scatter.
``real_emitter_rays`` draws such an emitter, so benchmarks can measure what the
difference costs. Simulator figures made with it are simulated, not measured.
"""

from __future__ import annotations

import numpy as np

from .. import pattern_geometry as pg

__all__ = ["real_emitter_rays", "GAP_SCALE_PITCH", "TURN_SCALE_RAD"]

# Shape of the structured part before it is scaled to the asked RMS: gap changes and
# minigrid turns drawn at about the size the fit to the real photos found
# (docs/pattern-calibration.md), so the two kinds mix as they do on the real emitter.
GAP_SCALE_PITCH = 0.03  # 1-sigma change of each minigrid step, pitch units
TURN_SCALE_RAD = 4e-3  # 1-sigma turn of each minigrid, rad


def real_emitter_rays(
    model, rng: np.random.Generator, structured_rms_mrad: float = 1.5, random_rms_mrad: float = 0.5
) -> np.ndarray:
    """(len(model), 3) unit rays (emitter frame, model's dot order) of a drawn emitter.

    model: a PatternModel (any phase, or "all"); rng: numpy Generator.
    The rays are the model's rays turned by the sum of two offset fields (mrad, in
    each ray's tangent basis, see pattern_geometry.tangent_basis):
    - structured: the change of every dot when both minigrid steps and the nine
      minigrid turns change by random amounts (GAP_SCALE_PITCH, TURN_SCALE_RAD),
      scaled so its RMS over the model's dots is exactly structured_rms_mrad;
    - random: independent isotropic per dot, scaled so its RMS over the model's
      dots is exactly random_rms_mrad.
    The two are drawn independently, so the total RMS angle to the model's rays is
    close to sqrt(structured^2 + random^2) (exactly, up to their small cross term).
    The structured field is computed on the published lattice; a gap or turn change
    moves dots the same way to first order on any nearby lattice."""
    if structured_rms_mrad < 0 or random_rms_mrad < 0:
        raise ValueError("RMS figures must be >= 0")
    rays = np.asarray(model.rays, dtype=np.float64)
    grid = np.asarray(model.grid_index)  # lattice_id, mx, my, row, col
    index = grid[:, 1:5]
    base = pg.LatticeGeometry()
    drawn = base.with_(
        step_x=base.step_x + rng.normal(0.0, GAP_SCALE_PITCH),
        step_y=base.step_y + rng.normal(0.0, GAP_SCALE_PITCH),
        turns_rad=tuple(rng.normal(0.0, TURN_SCALE_RAD, pg.N_MINIGRIDS)),
    )
    ref = pg.sphere_rays(pg.plane_points(base, index), base.sphere_scale)
    moved = pg.sphere_rays(pg.plane_points(drawn, index), base.sphere_scale)
    structured = _scaled(pg.tangent_offsets_mrad(moved, ref), structured_rms_mrad)
    scatter = _scaled(rng.normal(0.0, 1.0, (len(rays), 2)), random_rms_mrad)
    return pg.apply_corrections(rays, structured + scatter)


def _scaled(field: np.ndarray, rms: float) -> np.ndarray:
    now = float(np.sqrt((field**2).sum(axis=1).mean()))
    return field * (rms / now) if now > 0 else field
