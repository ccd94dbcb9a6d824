"""estimate_pose with the built-in model (the whole lattice) on frames of one
emission phase, of mixes and of all 576 dots: the pose, the phases matched, and
which absolute labellings the frame leaves open."""

from __future__ import annotations

import math

import numpy as np
import patterntrack as pt
import pytest


@pytest.fixture(scope="module")
def lattice():
    # The published geometry (gaps 0.26 / 0.30 pitch), where the gaps argument holds at
    # the estimator's phase_margin. With the refit's smaller gaps (0.213 / 0.215) a
    # whole-lattice frame still leaves three labellings within the margin (docs/phases.md).
    return pt.PatternModel.builtin("iphone-lidar-published")


class _Rays:
    def __init__(self, rays):
        self.rays = rays


def _angle_deg(Ra, Rb) -> float:
    return math.degrees(math.acos(np.clip((np.trace(Ra.T @ Rb) - 1) / 2, -1, 1)))


def _frame(lattice, phases, key="white-wall:0:1", index=15, seed=0):
    """A study frame showing the dots of `phases`; ids are lattice ids."""
    from patterntrack.camera import Camera
    from patterntrack.sim import geometry, study

    frame = list(study.cell_frames(key, seed=0, n_frames=index + 1))[index]
    lit = np.flatnonzero(np.isin(lattice.phase_index, phases))
    vis = geometry.visible_dots(
        _Rays(lattice.rays[lit]),
        frame.T_world_projector,
        frame.surface,
        frame.T_world_viewer,
        Camera.module_ir(),
    )
    rng = np.random.default_rng(seed)
    pts = vis.points_viewer + rng.normal(0, 0.001, vis.points_viewer.shape)
    T_vp = frame.T_world_viewer.inverse() @ frame.T_world_projector
    return pts, lit[vis.ids], T_vp


@pytest.mark.parametrize("phase", range(4))
def test_a_single_phase_leaves_its_absolute_phase_open(lattice, phase):
    pts, ids, T_vp = _frame(lattice, [phase])
    est = pt.estimate_pose(pts, lattice)
    assert est.ok, est.reason
    assert np.linalg.norm(est.t - T_vp.t) < 0.03
    # The frame cannot tell: the estimate takes the default phase (2), turned by the
    # rows between, at most ~2.3 deg per row of shift.
    assert est.matched_phases == [2]
    assert not est.phase_resolved
    # The truth is among the labellings left open (three rows away, a 4 deg turn, the
    # sphere map's distortion may already tell).
    open_phases = {p[0] for p in est.possible_phases}
    assert {phase, 2} <= open_phases and len(open_phases) >= 3
    assert _angle_deg(est.R, T_vp.R) < 2.5 * abs(phase - 2) + 1.0
    # Labels: the true ones moved by (2 - phase) rows.
    assert (
        np.mean(lattice.grid_index[est.matches, 3] - lattice.grid_index[ids, 3] == 2 - phase) > 0.9
    )


@pytest.mark.parametrize(
    "phases, possible",
    [
        ([0, 1, 2, 3], [[0, 1, 2, 3]]),
        ([1, 2], [[1, 2]]),  # its shifts by one row are {0,1} and {2,3}: other arrangements
        ([0, 3], [[0, 3]]),  # any shift carries a phase across a minigrid gap
        ([0, 1], [[0, 1], [2, 3]]),  # two rows down is the same arrangement
    ],
)
def test_mixes_pin_the_phase_where_the_minigrid_gaps_allow(lattice, phases, possible):
    pts, ids, T_vp = _frame(lattice, phases)
    est = pt.estimate_pose(pts, lattice)
    assert est.ok, est.reason
    assert sorted(est.possible_phases) == possible
    assert est.phase_resolved == (len(possible) == 1)
    assert np.linalg.norm(est.t - T_vp.t) < 0.03
    if est.phase_resolved:
        assert est.matched_phases == phases
        assert np.mean(est.matches == ids) > 0.9
        assert _angle_deg(est.R, T_vp.R) < 0.5
