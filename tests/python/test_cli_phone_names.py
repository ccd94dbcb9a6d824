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
