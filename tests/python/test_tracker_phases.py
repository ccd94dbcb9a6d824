"""The Tracker resolves the absolute emission phase over time: one frame of one
phase cannot tell it, a track through the emitter's rotation does, and a timing
label carries it across a lost track."""

from __future__ import annotations

import math

import numpy as np
import patterntrack as pt
import pytest


@pytest.fixture(scope="module")
def lattice():
    return pt.PatternModel.builtin("iphone-lidar")


class _Rays:
    def __init__(self, rays):
        self.rays = rays


def _angle_deg(Ra, Rb) -> float:
    return math.degrees(math.acos(np.clip((np.trace(Ra.T @ Rb) - 1) / 2, -1, 1)))


def _frames(lattice, phase_of_frame, n, key="white-wall:0:1", seed=0):
    """(points, truth T_vp, phase, time) of n study frames, frame k showing one phase."""
    from patterntrack.camera import Camera
    from patterntrack.sim import geometry, study

    cam = Camera.module_ir()
    rng = np.random.default_rng(seed)
    for k, frame in enumerate(study.cell_frames(key, seed=seed, n_frames=n)):
        phase = phase_of_frame(k)
        lit = np.flatnonzero(lattice.phase_index == phase)
        vis = geometry.visible_dots(
            _Rays(lattice.rays[lit]),
            frame.T_world_projector,
            frame.surface,
            frame.T_world_viewer,
            cam,
        )
        pts = vis.points_viewer + rng.normal(0, 0.001, vis.points_viewer.shape)
        yield (
            pts,
            frame.T_world_viewer.inverse() @ frame.T_world_projector,
            phase,
            frame.timestamp_s,
        )


def test_a_track_through_the_rotation_resolves_the_absolute_phase(lattice):
    tracker = pt.Tracker(lattice)
    resolved_at, errors = None, []
    for k, (pts, T_vp, phase, t) in enumerate(_frames(lattice, lambda k: k % 4, 30)):
        est = tracker.update(pts, t)
        assert est.ok, est.reason
        if k == 0:
            assert not tracker.phase_resolved  # one phase alone: all four open
        if tracker.phase_resolved and resolved_at is None:
            resolved_at = k
        if resolved_at is not None:
            assert est.matched_phases == [phase]
            errors.append(_angle_deg(est.raw_R, T_vp.R))
    assert resolved_at is not None and resolved_at <= 4
    assert np.mean(errors) < 0.5


def test_two_alternating_phases_never_claim_a_phase_the_frames_do_not_support(lattice):
    # A 59.9 Hz emitter at 30 FPS: the frames alternate phases 0 and 2, which a one-row
    # shift (phases 1 and 3) fits inside every minigrid. Whatever stays open, the truth
    # is among the possible phases, and a resolved track shows the true phase.
    tracker = pt.Tracker(lattice)
    for pts, _T, phase, t in _frames(lattice, lambda k: 2 * (k % 2), 30):
        est = tracker.update(pts, t)
        assert est.ok, est.reason
        assert all(0 <= k <= 3 for ph in est.possible_phases for k in ph)
        assert [phase] in est.possible_phases
        if tracker.phase_resolved:
            assert est.matched_phases == [phase]


def test_a_timing_label_keeps_the_phase_through_a_lost_track(lattice):
    tracker = pt.Tracker(lattice, lost_after=0.1)
    frames = list(_frames(lattice, lambda k: k % 4, 30))
    for k, (pts, _T, _phase, t) in enumerate(frames[:12]):
        tracker.update(pts, t, (7, 100 + k))  # emission index 100 + k lights phase k % 4
    assert tracker.phase_resolved
    # A gap: the track is lost; the next frame alone would leave its phase open.
    pts, T_vp, phase, t = frames[20]
    est = tracker.update(pts, t + 1.0, (7, 120))
    assert est.ok and tracker.phase_resolved and est.matched_phases == [phase]
    assert _angle_deg(est.R, T_vp.R) < 0.5


@pytest.mark.parametrize(
    ("key", "phase", "seed"), [("white-wall:0:1", 3, 1), ("white-wall:45left:1.5", 1, 1)]
)
def test_one_phase_at_15_fps_never_holds_the_roll_twin_as_ok(lattice, key, phase, seed):
    # A 60 Hz emitter caught every fourth emission (a module sharing 30 FPS between two
    # peers): one phase on every frame, whose roll twin lands on another phase and fits
    # nearly as well. The track may call a frame ambiguous, never the twin ok.
    tracker = pt.Tracker(lattice)
    ok = 0
    for pts, T_vp, _phase, t in list(_frames(lattice, lambda k: phase, 60, key=key, seed=seed))[
        ::2
    ]:
        est = tracker.update(pts, t)
        if est.ok:
            ok += 1
            assert _angle_deg(est.R, T_vp.R) < 5.0
    assert ok >= 24  # of 30 frames


def test_bad_timing_label_is_refused(lattice):
    tracker = pt.Tracker(lattice)
    with pytest.raises(ValueError, match="timing"):
        tracker.update(np.zeros((5, 3)) + [0, 0, 1], 0.0, (-1, 3))
    with pytest.raises(ValueError, match="timing"):
        tracker.update(np.zeros((5, 3)) + [0, 0, 1], 0.0, "label")
