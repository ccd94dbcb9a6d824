"""`session.PhoneNames`: free-running peers' poses labelled with the phone they are."""

from __future__ import annotations

import numpy as np
from patterntrack_cli.session import PeerPose, PhoneNames
from test_peer_identity import FPS, STREAM_HZ, HandHeld


def _pose(peer: str, t: float, T: np.ndarray, frame: str = "phone_world") -> PeerPose:
    return PeerPose(peer, "m1", t, T, frame, 100, 0.001, 0.9, np.eye(4), emitter_track=1)


def _run(names: PhoneNames, phones: dict, tracks: dict, t0: float, seconds: float) -> dict:
    """Phones stream their own poses; the host estimates each track's device pose in the
    observer's world (another world per track: a fixed offset). Returns the last names."""
    offset = np.eye(4)
    offset[:3, 3] = [0.5, -1.0, 2.0]
    last = {}
    for k in range(int(seconds * FPS)):
        t = t0 + k / FPS
        if k % int(FPS / STREAM_HZ) == 0:
            for name, body in phones.items():
                names.add_phone(name, t, body.at(t))
        for peer, body in tracks.items():
            last[peer] = names.name(_pose(peer, t, offset @ body.at(t)))
    return last


def test_tracks_get_their_phones_names_and_keep_them_while_still():
    a, b = HandHeld(21), HandHeld(22)
    names = PhoneNames()
    early = _run(names, {"alice": a, "bob": b}, {"m1/emitter1": a, "m1/emitter2": b}, 0, 1)
    assert early == {"m1/emitter1": None, "m1/emitter2": None}
    named = _run(names, {"alice": a, "bob": b}, {"m1/emitter1": a, "m1/emitter2": b}, 1, 7)
    assert named == {"m1/emitter1": "alice", "m1/emitter2": "bob"}
    # Both hold still for longer than the identifier's window: nothing tells them apart
    # any more, and each keeps its name.
    still_a, still_b = HandHeld(21, amplitude=0.0), HandHeld(22, amplitude=0.0)
    kept = _run(names, {"alice": still_a, "bob": still_b},
                {"m1/emitter1": still_a, "m1/emitter2": still_b}, 8, 12)  # fmt: skip
    assert kept == named


def test_a_name_is_dropped_once_no_phone_moves_like_the_track():
    a, stranger = HandHeld(23), HandHeld(24)
    names = PhoneNames()
    assert _run(names, {"alice": a}, {"m1/emitter1": a}, 0, 8)["m1/emitter1"] == "alice"
    # The track now follows a body whose phone does not stream (a reacquired track on
    # an unpaired phone): its name goes once the window holds its new motion.
    assert _run(names, {"alice": a}, {"m1/emitter1": stranger}, 8, 12)["m1/emitter1"] is None


def test_poses_outside_the_world_frame_or_slots_are_not_named():
    names = PhoneNames()
    assert names.name(_pose("m1/emitter1", 0.0, np.eye(4), frame="module_ir")) is None
    slot = _pose("m1/slot1", 0.0, np.eye(4))
    slot.emitter_track = None
    assert names.name(slot) is None


def test_the_modules_own_lidar_is_named_from_a_few_poses_and_nothing_else_is():
    from patterntrack.rigid_motion import exp_rotation
    from patterntrack_cli.session import OWN_EMITTER_POSES, is_own_emitter

    own = np.eye(4)
    own[:3, 3] = [0.021, 0.012, 0.004]  # the clip-on beside the phone's LiDAR, IR frame
    names = PhoneNames(own_emitters={"m1": own})

    def pose(T_ir_projector: np.ndarray, track: int = 3, module: str = "m1") -> PeerPose:
        p = _pose(f"{module}/emitter{track}", 0.0, np.eye(4), frame="module_ir")
        p.module, p.T_ir_projector, p.emitter_track = module, T_ir_projector, track
        return p

    near = own.copy()
    near[:3, 3] += [0.01, -0.005, 0.008]  # the estimate's error at a few cm baseline
    near[:3, :3] = exp_rotation(np.radians([2.0, -1.0, 1.0]))
    peer = np.eye(4)
    peer[:3, 3] = [0.3, -0.1, 1.1]  # across the table
    twin = own @ np.diag([-1.0, -1.0, 1.0, 1.0])  # the own pattern's roll twin
    beside = own.copy()
    beside[:3, 3] += [0.06, 0.0, 0.0]
    assert is_own_emitter(near, own) and is_own_emitter(twin, own)
    assert not is_own_emitter(peer, own) and not is_own_emitter(beside, own)
    assert not is_own_emitter(np.full((4, 4), np.nan), own)
    # A run of poses at the own LiDAR names the observer; fewer do not.
    got = [names.name(pose(near), observer="alice") for _ in range(OWN_EMITTER_POSES)]
    assert got == [None] * (OWN_EMITTER_POSES - 1) + ["alice"]
    # A peer's track with one frame posed on the own pattern (both in one exposure):
    # never the observer.
    track = [peer, peer, near, peer, peer, peer]
    assert all(names.name(pose(T, track=4), observer="alice") is None for T in track)
    # Nor a track that posed a peer and then the own LiDAR a few times: both patterns'
    # pulses fall in its exposures (one track to the lock), and it holds that peer.
    track = [peer] + [near] * OWN_EMITTER_POSES
    assert all(names.name(pose(T, track=6), observer="alice") is None for T in track)
    # Once the own track's poses leave the LiDAR, the name goes (motion decides).
    for _ in range(OWN_EMITTER_POSES):
        last = names.name(pose(peer), observer="alice")
    assert last is None
    # Another module's tracks, or no observer named: not judged as its own LiDAR.
    assert all(names.name(pose(near, module="m2"), observer="alice") is None for _ in range(5))
    assert all(names.name(pose(near, track=5)) is None for _ in range(5))


class _Twin:
    """A body's roll twin: the same device turned half a turn about its own z axis, as
    a track on the pattern's twin poses it (it moves the other way about that axis)."""

    def __init__(self, body):
        self.body = body
        self.flip = np.diag([-1.0, -1.0, 1.0, 1.0])

    def at(self, t: float) -> np.ndarray:
        return self.body.at(t) @ self.flip


def test_a_track_that_leaves_the_roll_twin_keeps_its_history_relabelled():
    def run(mark_relabelling: bool):
        a, b = HandHeld(25), HandHeld(26)
        names = PhoneNames()
        phones = {"alice": a, "bob": b}
        before = _run(names, phones, {"m1/emitter1": _Twin(a)}, 0, 3)  # on the twin
        assert before == {"m1/emitter1": None}
        # The tracker moves onto the truth (source "twin"): that pose is relabelled.
        offset = np.eye(4)
        offset[:3, 3] = [0.5, -1.0, 2.0]  # the observer's world, as _run has it
        switch = _pose("m1/emitter1", 3.0, offset @ a.at(3.0))
        switch.relabelled = mark_relabelling
        names.name(switch)
        return _run(names, phones, {"m1/emitter1": a}, 3 + 1 / 30, 1)["m1/emitter1"]

    # Its twin-labelled history, re-expressed in the new labelling, names it within a
    # second of the switch; taken as it was (no relabelling mark), the same poses do not.
    assert run(mark_relabelling=True) == "alice"
    assert run(mark_relabelling=False) is None
