"""`patterntrack.peer_identity`: emitter tracks named after the phones that move alike."""

from __future__ import annotations

import math

import numpy as np
import pytest
from patterntrack.peer_identity import IdentityParams, PeerIdentifier
from patterntrack.rigid_motion import exp_rotation, interpolate_pose

FPS = 30.0  # module dot frames, Hz
STREAM_HZ = 10.0  # phone pose stream, Hz


def _pose(R, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


class HandHeld:
    """A smooth hand-held trajectory in a phone's own world: sums of slow sines,
    about 0.15 m and 15 deg of sway (amplitude scales both; 0 holds still)."""

    def __init__(self, seed: int, amplitude: float = 1.0) -> None:
        rng = np.random.default_rng(seed)
        self.freq = rng.uniform(0.15, 0.6, (2, 3, 3))  # Hz: (trans/rot, axis, term)
        self.phase = rng.uniform(0, 2 * math.pi, (2, 3, 3))
        self.amplitude = amplitude
        self.origin = _pose(exp_rotation(rng.normal(0, 1, 3)), rng.uniform(-2, 2, 3))

    def at(self, t: float) -> np.ndarray:
        s = np.sin(2 * math.pi * self.freq * t + self.phase).sum(axis=2) / 3
        a = self.amplitude
        motion = _pose(exp_rotation(s[1] * math.radians(15) * a), s[0] * 0.15 * a)
        return self.origin @ motion


def _noisy(T: np.ndarray, rng, trans_m: float, rot_deg: float) -> np.ndarray:
    turn = exp_rotation(rng.normal(0, math.radians(rot_deg), 3))
    return T @ _pose(turn, rng.normal(0, trans_m, 3))


def _feed(ident, phones: dict, tracks: dict, seconds: float, seed: int = 0, lag_s: float = 0.0):
    """Streams `phones` (name -> HandHeld) and observes `tracks` (key -> HandHeld) from
    another world (a fixed transform per track) with estimator noise (1 cm, 0.5 deg)."""
    rng = np.random.default_rng(seed)
    worlds = {k: _pose(exp_rotation(rng.normal(0, 1, 3)), rng.uniform(-3, 3, 3)) for k in tracks}
    for k in range(int(seconds * FPS)):
        t = k / FPS
        for key, body in tracks.items():
            ident.add_track(key, t, worlds[key] @ _noisy(body.at(t), rng, 0.01, 0.5))
        if k % int(FPS / STREAM_HZ) == 0:
            ts = t + rng.normal(0, 0.005)  # stream timestamps: a few ms of jitter
            for name, body in phones.items():
                ident.add_phone(name, ts + lag_s, _noisy(body.at(ts), rng, 0.002, 0.1))


def test_two_moving_phones_are_told_apart():
    a, b = HandHeld(1), HandHeld(2)
    ident = PeerIdentifier()
    _feed(ident, {"phone-A": a, "phone-B": b}, {7: a, 9: b}, seconds=8)
    first, second = ident.identify(7), ident.identify(9)
    assert (first.phone, second.phone) == ("phone-A", "phone-B"), (first, second)
    assert first.margin >= IdentityParams().min_margin and first.mean_cost < 6


def test_no_name_before_enough_motion():
    a, b = HandHeld(3), HandHeld(4)
    ident = PeerIdentifier()
    _feed(ident, {"phone-A": a, "phone-B": b}, {1: a}, seconds=1.2)
    answer = ident.identify(1)
    assert answer.phone is None and "motions" in answer.reason


def test_phones_holding_still_are_not_named():
    a, b = HandHeld(5, amplitude=0.0), HandHeld(6, amplitude=0.0)
    ident = PeerIdentifier()
    _feed(ident, {"phone-A": a, "phone-B": b}, {1: a}, seconds=8)
    answer = ident.identify(1)
    assert answer.phone is None and "motion" in answer.reason


def test_a_phone_that_does_not_stream_is_not_given_another_name():
    unpaired, paired = HandHeld(7), HandHeld(8)
    ident = PeerIdentifier()
    _feed(ident, {"phone-A": paired}, {1: unpaired}, seconds=8)
    answer = ident.identify(1)
    assert answer.phone is None and answer.reason


def test_a_stream_lagging_the_host_clock_by_tens_of_ms_still_matches():
    a, b = HandHeld(9), HandHeld(10)
    ident = PeerIdentifier()
    _feed(ident, {"phone-A": a, "phone-B": b}, {1: a, 2: b}, seconds=8, lag_s=0.04)
    assert (ident.identify(1).phone, ident.identify(2).phone) == ("phone-A", "phone-B")


def test_one_gross_outlier_does_not_veto_the_right_phone():
    a, b = HandHeld(11), HandHeld(12)
    phones = {"phone-A": a, "phone-B": b}
    world = _pose(exp_rotation(np.array([0.3, -0.2, 1.0])), [1.0, -2.0, 0.5])
    twin = np.diag([-1.0, -1.0, 1.0, 1.0])  # half a turn about the device's z axis

    def identify(**params):
        ident = PeerIdentifier(IdentityParams(**params))
        for k in range(int(6 * FPS)):
            t = k / FPS
            # One frame at 3 s posed on the roll twin: the motions through it are off.
            T = world @ a.at(t) @ (twin if k == 3 * FPS else np.eye(4))
            ident.add_track(1, t, T)
            if k % int(FPS / STREAM_HZ) == 0:
                for name, body in phones.items():
                    ident.add_phone(name, t, body.at(t))
        return ident.identify(1)

    answer = identify()
    assert answer.phone == "phone-A", answer
    assert answer.mean_cost < IdentityParams().max_mean_cost
    # Uncapped, that one motion vetoes the right phone.
    assert identify(max_motion_cost=math.inf).phone is None


def test_bad_poses_are_refused_and_counted():
    ident = PeerIdentifier()
    bad = np.eye(4)
    bad[0, 3] = math.nan
    ident.add_track(1, 0.0, bad)
    ident.add_phone("phone-A", 0.0, np.diag([2.0, 1.0, 1.0, 1.0]))  # not a rotation
    ident.add_track(1, math.inf, np.eye(4))
    assert ident.rejected == 3
    assert ident.identify(1).reason == "no poses of this track"


def test_interpolate_pose_halves_rotation_and_translation():
    T0 = np.eye(4)
    T1 = _pose(exp_rotation(np.array([0, 0, math.radians(40)])), [0.2, 0, 0])
    mid = interpolate_pose(T0, T1, 0.5)
    angle = math.degrees(math.acos((np.trace(mid[:3, :3]) - 1) / 2))
    assert angle == pytest.approx(20.0, abs=1e-6)
    assert mid[:3, 3] == pytest.approx([0.1, 0, 0])
    assert interpolate_pose(T0, T1, 1.0) == pytest.approx(T1)
