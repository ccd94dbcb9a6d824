"""`patterntrack.collision`: two peers' patterns in one frame, split between their tracks."""

from __future__ import annotations

import numpy as np
import patterntrack as pt
from fake_module import peer_dots
from patterntrack.collision import split_between_tracks
from patterntrack.rigid_motion import exp_rotation

MODEL = pt.PatternModel.builtin("iphone-lidar")


def _peer(rng):
    """A projector 0.4-0.9 m above the 0.8 m plane, turned up to ~20 deg, and its dots."""
    while True:
        R = exp_rotation(rng.normal(0, 0.2, 3))
        t = np.array([rng.uniform(-0.4, 0.4), rng.uniform(-0.3, 0.3), rng.uniform(-0.1, 0.4)])
        _, pts = peer_dots(R, t)
        if len(pts) >= 30:
            return R, t, pts


def _predicted(R, t, rng):
    """A track's prior from its last two poses at constant velocity: off by what a
    hand-held device's acceleration adds in a frame (0.1 deg, 1 mm; unpredicted, 20
    deg/s and 0.2 m/s at 30 FPS would be 0.67 deg and 7 mm)."""
    turn = rng.normal(0, 1, 3)
    move = rng.normal(0, 1, 3)
    dR = exp_rotation(turn / np.linalg.norm(turn) * np.radians(0.1))
    return dR @ R, t + 0.001 * move / np.linalg.norm(move)


def _mixed(seed):
    rng = np.random.default_rng(seed)
    (Ra, ta, a), (Rb, tb, b) = _peer(rng), _peer(rng)
    pts = np.vstack([a, b]) + rng.normal(0, 0.003, (len(a) + len(b), 3))  # 3 mm noise
    owner = np.r_[np.zeros(len(a)), np.ones(len(b))]
    priors = {"a": _predicted(Ra, ta, rng), "b": _predicted(Rb, tb, rng)}
    return split_between_tracks(pts, priors, MODEL, favoured="a"), owner


def test_mixed_frames_are_split_between_both_tracks():
    own, foreign = [], []
    for seed in range(20):
        masks, owner = _mixed(seed)
        assert set(masks) == {"a", "b"} and not (masks["a"] & masks["b"]).any()
        for key, mine in (("a", 0), ("b", 1)):
            own.append(masks[key].sum() / (owner == mine).sum())
            foreign.append((owner[masks[key]] != mine).mean())
    # The frame's own emitter ("a") keeps the dots within its reach that the other
    # track does not explain much better, so it takes some of the other's dots.
    assert np.median(own) >= 0.85 and min(own) >= 0.4
    assert np.median(foreign) <= 0.1


def test_a_frame_of_one_peer_stays_with_its_track():
    false_splits, kept = 0, []
    for seed in range(60):
        rng = np.random.default_rng(1000 + seed)
        (Ra, ta, a), (Rb, tb, _) = _peer(rng), _peer(rng)
        a = a + rng.normal(0, 0.003, a.shape)
        priors = {"a": _predicted(Ra, ta, rng), "b": _predicted(Rb, tb, rng)}
        masks = split_between_tracks(a, priors, MODEL, favoured="a")
        kept.append(masks["a"].sum() / len(a))  # the rest: beyond reach under the noise
        false_splits += "b" in masks
    assert false_splits <= 1  # chance claims of the other track's lattice
    assert np.median(kept) >= 0.85 and min(kept) >= 0.6


def test_no_predictions_or_no_points_split_nothing():
    assert split_between_tracks(np.zeros((0, 3)), {"a": (np.eye(3), np.zeros(3))}, MODEL) == {}
    assert split_between_tracks(np.ones((5, 3)), {}, MODEL) == {}
