"""Robustness bench: the pose SDK on scenes drawn independently of the simulator.

`patterntrack.sim` renders the study grid the estimator was tuned on. This
package draws frames from a second, separately written scene distribution
(its own ray casting, surfaces, noise model, dropout, occluding edges and stray
points; nothing from `patterntrack.sim`) with broader ranges, so a figure from
it says how the SDK does on scenes nobody tuned for. Every figure is from a
simulation, not from a real capture.

Modules, each one concept:

| module | what it holds |
| --- | --- |
| `seeds` | the seeds reserved for reporting and the rule that guards them |
| `surfaces` | finite planar patches, ray casting, the layouts (plane, corner, table edge, box) |
| `scene` | one scene: layout, materials, viewer and projector placement, noise levels |
| `observe` | one frame's dots: visibility, dimness dropout, edges, border, strays, noise |
| `motion` | hand-held trajectories (drift, sway, tremor) for tracked sequences |
| `bench` | the single-frame and tracked runs and their figures |

Run it with `patterntrack bench --independent` (tuning seeds) or
`patterntrack bench --independent --report` (the reserved reporting seeds,
shipped estimator defaults only). docs/robustness.md describes the distribution
and the figures.
"""

from .seeds import REPORT_SEEDS, ReservedSeedError, check_seed

__all__ = ["REPORT_SEEDS", "ReservedSeedError", "check_seed"]
