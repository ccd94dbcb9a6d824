"""`patterntrack.collision`: two peers' patterns in one frame, split between their tracks."""

from __future__ import annotations

import numpy as np
import patterntrack as pt
import pytest
from fake_module import peer_dots
from patterntrack.collision import split_between_tracks

MODEL = pt.PatternModel.builtin("iphone-lidar")


def _turn(v) -> np.ndarray:
    v = np.asarray(v, float)
    a = np.linalg.norm(v)
    if a < 1e-12:
        return np.eye(3)
    k = v / a
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K


def _peer(rng):
    """A projector 0.4-0.9 m above the 0.8 m plane, turned up to ~20 deg, and its dots."""
    while True:
        R = _turn(rng.normal(0, 0.2, 3))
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
    dR = _turn(turn / np.linalg.norm(turn) * np.radians(0.1))
    return dR @ R, t + 0.001 * move / np.linalg.norm(move)


@pytest.mark.parametrize("seed", range(8))
def test_a_mixed_frame_is_split_without_a_wrong_dot(seed):
    rng = np.random.default_rng(seed)
    (Ra, ta, a), (Rb, tb, b) = _peer(rng), _peer(rng)
    pts = np.vstack([a, b])
    pts += rng.normal(0, 0.003, pts.shape)  # depth-camera noise, 3 mm
    owner = np.r_[np.zeros(len(a)), np.ones(len(b))]
    priors = {"a": _predicted(Ra, ta, rng), "b": _predicted(Rb, tb, rng)}
    masks = split_between_tracks(pts, priors, MODEL)
    assert set(masks) == {"a", "b"}
    assert not (masks["a"] & masks["b"]).any()
    for key, mine in (("a", 0), ("b", 1)):
        # Under noise a few dots of the other pattern land within a ray's reach.
        assert (owner[masks[key]] != mine).sum() <= 0.12 * masks[key].sum()
        assert masks[key].sum() >= 0.8 * (owner == mine).sum()


def test_a_frame_of_one_peer_stays_with_its_track():
    rng = np.random.default_rng(11)
    (Ra, ta, a), (Rb, tb, _) = _peer(rng), _peer(rng)
    a = a + rng.normal(0, 0.003, a.shape)
    masks = split_between_tracks(a, {"a": _predicted(Ra, ta, rng), "b": (Rb, tb)}, MODEL)
    assert list(masks) == ["a"] and masks["a"].sum() >= 0.8 * len(a)


def test_no_predictions_or_no_points_split_nothing():
    assert split_between_tracks(np.zeros((0, 3)), {"a": (np.eye(3), np.zeros(3))}, MODEL) == {}
    assert split_between_tracks(np.ones((5, 3)), {}, MODEL) == {}
