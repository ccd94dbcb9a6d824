"""Two peers' patterns in one frame: the dots split between the tracks that explain them.

Free-running phones drift through each other every few minutes: for seconds their
pulses fall in one exposure, and a module's frame holds both patterns mixed (on a
rolling shutter in the same rows, so no band tells them apart). One pose cannot
explain both, and the search finds one at best. A track that is following its peer
predicts where its pattern lies (its last two poses at constant velocity: off by a
frame's unpredicted hand-held motion, ~0.1 deg and ~1 mm). A dot goes to the track
that puts it nearest one of its pattern's rays r_i, seen from that track's projector,

    angle = min_i acos(r_i . R^T (p - t) / |p - t|)    (radians; p viewer frame, metres)

measured against what the dot's noise allows, and to no track when none is within
reach; a dot within reach of the frame's own emitter's track leaves it only for a
track whose ray lies over three times nearer. Each track then gets only its own
dots; its Tracker refines them. A track claims at least MIN_CLAIMED_DOTS: on frames
of one pattern, the other track's lattice claimed 8-11 dots by chance on 5 % of
frames, 12 on 1 of 300. A pattern no track predicts can lose dots to another track's
rays, so the frame's own emitter's track must be among the predictions for its dots
to stay its own.
"""

from __future__ import annotations

import numpy as np

from ._core import PatternModel

MIN_CLAIMED_DOTS = 12  # fewer are chance coincidences of two lattices (8-11 seen)
# A dot belongs to a track when it lies near one of its pattern's rays, seen from the
# track's projector: within 3 sigma of the dots' position noise (a depth lookup's
# 3 mm + 0.4 % of range from the module, as the estimator's default noise model) over
# their distance from the projector, and never beyond a third of the whole lattice's
# nearest-ray spacing (37 mrad), where a dot could as well belong to the next ray.
DOT_SIGMA_M = 0.003
DOT_SIGMA_SHARE = 0.004
MAX_DOT_ANGLE_RAD = 0.012
# On a dense lattice a third of any other pattern's dots fall within some ray's reach
# by chance, so a dot within reach of the frame's own emitter's track stays with it
# unless another track's ray lies over three times nearer (chance: ~0.3 % of dots).
CLEAR_RATIO = 0.3


def _ray_angles(pts: np.ndarray, R: np.ndarray, t: np.ndarray, rays: np.ndarray) -> np.ndarray:
    """(N,) angle from each point to its nearest model ray, seen from (R, t), over the
    angle its noise allows (a dot within its noise of a ray: <= 1)."""
    d = (pts - t) @ R  # rows: R^T (p - t), projector frame
    reach = np.linalg.norm(d, axis=1)
    angle = np.arccos(np.clip((d / reach[:, None] @ rays.T).max(axis=1), -1.0, 1.0))
    sigma = DOT_SIGMA_M + DOT_SIGMA_SHARE * np.linalg.norm(pts, axis=1)
    return angle / np.minimum(3.0 * sigma / reach, MAX_DOT_ANGLE_RAD)


def split_between_tracks(
    points: np.ndarray,
    priors: dict,
    model: PatternModel,
    favoured=None,
    min_dots: int = MIN_CLAIMED_DOTS,
) -> dict:
    """Masks over `points` ((N, 3) metres, viewer IR frame), one per track of `priors`
    (key -> (R, t), the track's predicted T_viewer_projector) that claims at least
    `min_dots` of them; a dot is in at most one mask. `favoured`: the key of the
    emission the frame was steered at, which keeps a dot within its reach unless
    another track's ray lies CLEAR_RATIO times nearer."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if not priors or not len(pts):
        return {}
    keys = list(priors)
    rays = model.rays
    angles = np.stack(
        [
            _ray_angles(pts, np.asarray(R, float), np.asarray(t, float), rays)
            for R, t in priors.values()
        ]
    )
    owner = np.argmin(angles, axis=0)
    near = angles.min(axis=0) <= 1.0
    if favoured in priors:
        f = keys.index(favoured)
        best = angles[owner, np.arange(len(pts))]
        keep = (angles[f] <= 1.0) & (best > CLEAR_RATIO * angles[f])
        owner[keep] = f
    masks = {k: near & (owner == i) for i, k in enumerate(keys)}
    return {k: m for k, m in masks.items() if m.sum() >= min_dots}
