"""ARKit duty cycling for crowded rooms: which phones run their sessions when, the
requests asked ahead of each slot, and the host's `emitter` reply on the phone stream."""

from __future__ import annotations

import json
import socket

import numpy as np
import pytest
from patterntrack.links import DutyCycle
from patterntrack_cli.phone_stream import PhoneStream, phone_message

PHONES = [f"p{i}" for i in range(8)]


def test_eight_phones_run_three_at_a_time_in_turn():
    d = DutyCycle(PHONES, max_running=3, slot_s=6.0, ask_ahead_s=1.5)
    assert d.needed
    assert d.groups == [["p0", "p3", "p6"], ["p1", "p4", "p7"], ["p2", "p5"]]
    assert d.running(0.0) == {"p0", "p3", "p6"}
    assert d.running(6.0) == {"p1", "p4", "p7"}
    assert d.running(18.5) == d.running(0.5)
    # Every phone runs one slot in three; never more than three at once.
    on = {p: 0 for p in PHONES}
    for k in range(30):
        running = d.running(k * 6.0 + 1.0)
        assert len(running) <= 3
        for p in running:
            on[p] += 1
    assert set(on.values()) == {10}


def test_requests_go_out_ahead_of_each_slot_and_only_once():
    d = DutyCycle(PHONES, max_running=3, slot_s=6.0, ask_ahead_s=1.5)
    first = dict(d.requests(0.0))
    assert first == {p: p in {"p0", "p3", "p6"} for p in PHONES}
    assert d.requests(1.0) == [] and d.requests(4.4) == []
    # 1.5 s before slot 1: group 0 pauses, group 1 runs; group 2 was asked to pause already.
    assert dict(d.requests(4.5)) == {"p0": False, "p3": False, "p6": False,
                                     "p1": True, "p4": True, "p7": True}  # fmt: skip
    assert d.requests(5.0) == []


def test_a_room_timing_alone_serves_runs_every_session():
    d = DutyCycle(PHONES[:3], max_running=3)
    assert not d.needed
    assert d.requests(0.0) == [("p0", True), ("p1", True), ("p2", True)]
    assert d.requests(100.0) == []
    with pytest.raises(ValueError, match="unique"):
        DutyCycle(["a", "a"])
    with pytest.raises(ValueError, match="ask_ahead_s"):
        DutyCycle(PHONES, slot_s=1.0, ask_ahead_s=1.5)


def test_the_emitter_reply_reaches_the_phone_at_its_stream_address():
    stream = PhoneStream("127.0.0.1", 0)
    phone = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    phone.bind(("127.0.0.1", 0))
    phone.settimeout(3)
    try:
        assert not stream.send_emitter("alice", False)  # not heard yet
        msg = phone_message("iphone-13-pro", np.eye(3), np.zeros(3), None, name="alice")
        phone.sendto(msg, ("127.0.0.1", stream.port))
        assert stream.wait(3) is not None
        assert stream.send_emitter("alice", False)
        reply = json.loads(phone.recv(4096))
        assert reply["type"] == "emitter" and reply["version"] == 1
        assert reply["name"] == "alice" and reply["run"] is False
        assert isinstance(reply["timestamp"], float)
    finally:
        phone.close()
        stream.close()
