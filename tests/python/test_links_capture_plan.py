"""The host's capture plan for free-running modules: leave out the module's own phone's
emitter tracks once they are named, send again only when they change."""

from __future__ import annotations

from patterntrack import wire
from patterntrack.links import OwnEmitterPlanner
from patterntrack.links.capture_plan import MAX_TRACKS, describe

MOD, OTHER_MOD = 0xA1, 0xB2


def sent(planner: OwnEmitterPlanner, module_id: int, plan):
    if plan is not None:
        planner.sent(module_id, plan)
    return None if plan is None else (plan.mode, plan.emitter_tracks)


def test_own_track_is_left_out_once_named_and_again_when_its_id_changes():
    p = OwnEmitterPlanner()
    assert sent(p, MOD, p.observe(MOD, 2, None, "alice")) is None  # not named yet
    assert sent(p, MOD, p.observe(MOD, 5, "bob", "alice")) is None  # a peer: nothing to skip
    assert sent(p, MOD, p.observe(MOD, 2, "alice", "alice")) == ("all_except", [2])
    assert p.observe(MOD, 2, "alice", "alice") is None  # unchanged: not sent again
    assert p.observe(MOD, 5, "bob", "alice") is None
    # The own emitter was lost and found again as track 9: a new plan lists both ids
    # (the module follows no id it does not track).
    assert sent(p, MOD, p.observe(MOD, 9, "alice", "alice")) == ("all_except", [2, 9])
    # Track 2 turns out to be another phone: it is followed again.
    assert sent(p, MOD, p.observe(MOD, 2, "carol", "alice")) == ("all_except", [9])
    # PhoneNames keeps a name through still stretches and drops it once no phone moves
    # like the track: then the track is followed again.
    assert sent(p, MOD, p.observe(MOD, 9, None, "alice")) == ("all_except", [])
    assert p.own_tracks(MOD, "alice") == ()
    # Modules are planned apart; sweeping frames (track 0) name nothing.
    assert p.observe(OTHER_MOD, 0, "alice", "alice") is None
    assert sent(p, OTHER_MOD, p.observe(OTHER_MOD, 9, "alice", "alice")) == ("all_except", [9])


def test_no_observer_means_no_plan_and_the_list_stays_within_the_wire_limit():
    p = OwnEmitterPlanner()
    assert p.observe(MOD, 3, "alice", None) is None
    for t in range(1, MAX_TRACKS + 6):
        plan = p.observe(MOD, t, "alice", "alice")
        if plan is not None:
            p.sent(MOD, plan)
            wire.encode(MOD, plan)  # always a valid capture plan
    assert p.own_tracks(MOD, "alice") == tuple(range(6, MAX_TRACKS + 6))


def test_describe():
    assert describe(wire.CapturePlan("all_except", [3])) == "every emitter but tracks 3"
    assert describe(wire.CapturePlan("all_except", [])) == "every emitter"
    assert describe(wire.CapturePlan("only", [2, 5])) == "only emitter tracks 2, 5"
