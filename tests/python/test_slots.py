"""Slot schedule, collision detector and random back-off."""

from __future__ import annotations

import numpy as np
import patterntrack as pt
import pytest
from patterntrack.slots import (
    CollisionDetector,
    Observation,
    SlotSchedule,
    SlotScheduler,
    SlotVerdict,
    simulate_backoff,
)

K = np.array([[450.0, 0, 320], [0, 450.0, 180], [0, 0, 1]])
RAYS = pt.PatternModel.builtin("iphone-lidar", "rows-2-6-10-14").rays


def _rot(rx: float, ry: float, rz: float) -> np.ndarray:
    cx, sx, cy, sy, cz, sz = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    rot_x = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    rot_y = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rot_z = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rot_z @ rot_y @ rot_x


def _view(rng: np.random.Generator, plane=None) -> np.ndarray:
    """Pixel centroids (N, 2) of one projector's dots on a tilted plane, seen by a
    640x360 pinhole viewer; plane n.x = d in the viewer frame."""
    if plane is None:
        n = _rot(*rng.uniform(-0.9, 0.9, 2), 0) @ np.array([0, 0, -1.0])
        dist = rng.uniform(0.5, 1.5)
        plane = (n, n @ np.array([0, 0, dist]), dist)
    n, d, dist = plane
    aim = np.array([*rng.uniform(-0.25, 0.25, 2), dist])
    R = _rot(*rng.uniform(-0.4, 0.4, 2), rng.uniform(-np.pi, np.pi))
    t = aim - R @ np.array([0, 0, rng.uniform(0.5, 1.5)])
    r = RAYS @ R.T
    s = (d - n @ t) / (r @ n)
    X = t + s[:, None] * r
    X = X[(s > 0) & (X[:, 2] > 0.1)]
    uv = X @ K.T
    uv = uv[:, :2] / uv[:, 2:]
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < 640) & (uv[:, 1] >= 0) & (uv[:, 1] < 360)
    return uv[inside] + rng.normal(0, 0.15, (int(inside.sum()), 2))


def _views(seed: int, count: int):
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < count:
        n = _rot(*rng.uniform(-0.9, 0.9, 2), 0) @ np.array([0, 0, -1.0])
        dist = rng.uniform(0.5, 1.5)
        plane = (n, n @ np.array([0, 0, dist]), dist)
        a, b = _view(rng, plane), _view(rng, plane)
        if len(a) >= 12 and len(b) >= 12:
            out.append((a, b))
    return out


def test_single_pattern_is_clean_and_overlap_is_a_collision():
    det = CollisionDetector()
    pairs = _views(3, 120)
    single = [det.classify(a).verdict for a, _ in pairs]
    double = [det.classify(np.vstack([a, b])).verdict for a, b in pairs]
    assert single.count(SlotVerdict.CLEAN) >= 0.95 * len(pairs)
    assert double.count(SlotVerdict.COLLISION) >= 0.95 * len(pairs)


def test_same_pattern_twice_with_small_offset_is_a_collision():
    rng = np.random.default_rng(11)
    a = next(a for a, _ in _views(5, 10) if len(a) > 40)
    b = a + np.array([7.0, 4.0]) + rng.normal(0, 0.1, a.shape)
    assert det_verdict(np.vstack([a, b])) is SlotVerdict.COLLISION


def det_verdict(uv):
    return CollisionDetector().classify(uv).verdict


def test_too_many_dots_is_a_collision_even_on_one_lattice():
    # A perfect 16 x 16 grid (256 dots) is one lattice but more than one phase holds.
    g = np.stack(np.meshgrid(np.arange(16), np.arange(16)), -1).reshape(-1, 2) * 20.0 + 10
    obs = CollisionDetector().classify(g)
    assert obs.verdict is SlotVerdict.COLLISION and "one phase" in obs.reason
    assert CollisionDetector().classify(g[:100]).verdict is SlotVerdict.CLEAN


def test_few_dots_are_empty_and_low_inlier_share_is_a_collision():
    det = CollisionDetector()
    assert det.classify(np.zeros((0, 2))).verdict is SlotVerdict.EMPTY
    assert det.classify(np.array([[1.0, 2.0], [30.0, 2.0]])).verdict is SlotVerdict.EMPTY
    a = next(a for a, _ in _views(9, 10) if len(a) > 40)
    assert det.classify(a, inlier_share=0.95).verdict is SlotVerdict.CLEAN
    assert det.classify(a, inlier_share=0.5).verdict is SlotVerdict.COLLISION


def test_bad_input_is_rejected_clearly():
    det = CollisionDetector()
    with pytest.raises(ValueError, match="shape"):
        det.classify(np.zeros((5, 3)))
    with pytest.raises(ValueError, match="NaN"):
        det.classify(np.array([[np.nan, 1.0]] * 8))
    with pytest.raises(ValueError, match="slot"):
        SlotSchedule(4, 0.01, {1: 4})
    with pytest.raises(ValueError, match="positive"):
        SlotSchedule(4, 0.0, {})
    sched = SlotScheduler(2, 0.01, seed=0)
    sched.join(1)
    sched.join(2)
    with pytest.raises(ValueError, match="already"):
        sched.join(1)
    with pytest.raises(ValueError, match="no room"):
        sched.join(3)
    with pytest.raises(ValueError, match="slot 5"):
        sched.report(5, Observation(SlotVerdict.CLEAN, 10, 0.0))


def test_schedule_timing_and_capture_slots():
    s = SlotSchedule(4, 1 / 120, {10: 0, 11: 2, 12: 3}, start_ns=1_000)
    assert s.superframe_s == pytest.approx(1 / 30)
    assert s.emitters(2) == [11] and s.emitters(1) == []
    assert s.capture_slots(10) == [2, 3]
    assert s.slot_at(s.slot_start_ns(5, 3) + 10) == (5, 3)
    assert s.slot_at(s.slot_start_ns(5, 3) - 10) == (5, 2)
    assert s.is_collision_free()
    assert not SlotSchedule(4, 0.01, {1: 2, 2: 2}).is_collision_free()


def _run_to_clean(n_devices: int, seed: int) -> SlotScheduler:
    return simulate_backoff(n_devices, seed)


@pytest.mark.parametrize("n", [2, 3, 5, 8])
def test_back_off_reaches_a_collision_free_schedule(n):
    for seed in range(5):
        sched = _run_to_clean(n, seed)
        assert sched.converged, f"{n} devices, seed {seed}: still colliding"
        assert sched.schedule.is_collision_free()
        # Every module captures every peer once per superframe.
        for dev in sched.schedule.assignment:
            peers = sched.schedule.peers_seen(dev)
            assert peers == sorted(d for d in sched.schedule.assignment if d != dev)


def test_clean_schedule_is_kept_and_back_off_is_random():
    sched = _run_to_clean(8, seed=1)
    before = sched.schedule
    for _ in range(3):
        for slot in range(8):
            sched.report(slot, Observation(SlotVerdict.CLEAN, 100, 0.0))
        assert sched.end_superframe() is before
    finals = {tuple(sorted(_run_to_clean(6, seed=s).schedule.assignment.items())) for s in range(6)}
    assert len(finals) > 1


def test_one_false_alarm_does_not_move_a_device():
    sched = SlotScheduler(3, 0.01, seed=0)
    for d, slot in ((1, 0), (2, 1), (3, 2)):
        sched.join(d, slot)
    epoch = sched.schedule.epoch
    sched.report(0, Observation(SlotVerdict.CLEAN, 50, 0.0))
    sched.report(0, Observation(SlotVerdict.CLEAN, 50, 0.0))
    sched.report(0, Observation(SlotVerdict.COLLISION, 50, 0.3))
    sched.end_superframe()
    assert sched.schedule.epoch == epoch and sched.converged


def test_simulated_collision_frames_are_flagged():
    """On the simulator's rendered spots (truth centroids of every pattern in the
    image), a frame with a second peer in the slot is a collision, one without is not."""
    from patterntrack.capture import truth_peers
    from patterntrack.sim import scenes

    det = CollisionDetector()
    for collision in (False, True):
        opts = scenes.SceneOptions(collision=collision, noise=False, depth=False)
        for fr in scenes.simulate("study:wood-table:60:1.0", 4, seed=2, options=opts):
            peers = truth_peers(fr.meta)
            uv = np.vstack([p.centroids[np.isfinite(p.centroids).all(axis=1)] for p in peers])
            verdict = det.classify(uv).verdict
            want = SlotVerdict.COLLISION if collision else SlotVerdict.CLEAN
            assert verdict is want, (collision, fr.index, [len(p.ids) for p in peers])
