"""The host's capture plan for modules locked on to free-running emitters.

A module sees its own phone's dot pattern on the table as well as its peers', and
its passive lock would spend a share of its frames on that emitter. Once the host
knows which of a module's emitter tracks is its own phone (``PhoneNames``: the track
that moves like the observer phone itself), ``OwnEmitterPlanner`` plans a
``wire.CapturePlan`` that leaves those tracks out, so every frame goes to a peer.
Track ids are the module's own (its dot frames' lock labels): a lost and found
emitter, or a restarted lock, gets a new id, so the plan follows the naming and is
sent again whenever the set of own tracks changes.
"""

from __future__ import annotations

from .. import wire

MAX_TRACKS = 32  # tracks one capture plan lists (wire.CapturePlan)


class OwnEmitterPlanner:
    """Per module, the emitter tracks named as its own phone, and the plan to send."""

    def __init__(self) -> None:
        self._named: dict[int, dict[int, str | None]] = {}  # module -> track -> phone
        self._sent: dict[int, tuple[int, ...]] = {}  # module -> own tracks of the last plan

    def observe(
        self, module_id: int, emitter_track: int, phone: str | None, own_phone: str | None
    ) -> wire.CapturePlan | None:
        """Record what a track is named now (`phone`, as ``PhoneNames.name`` returns it;
        None: no phone). Returns the plan to send when the module's own tracks (named
        `own_phone`) changed, else None."""
        if emitter_track < 1:
            return None  # sweeping frames name no track
        named = self._named.setdefault(module_id, {})
        if phone is None and emitter_track not in named:
            return None
        named[emitter_track] = phone
        own = self.own_tracks(module_id, own_phone)
        if own == self._sent.get(module_id, ()):
            return None
        return wire.CapturePlan("all_except", list(own))

    def own_tracks(self, module_id: int, own_phone: str | None) -> tuple[int, ...]:
        """The newest tracks (at most MAX_TRACKS, ascending) named `own_phone`."""
        if own_phone is None:
            return ()
        named = self._named.get(module_id, {})
        own = sorted(t for t, p in named.items() if p == own_phone)
        return tuple(own[-MAX_TRACKS:])

    def sent(self, module_id: int, plan: wire.CapturePlan) -> None:
        """The module accepted (or was sent) `plan`."""
        self._sent[module_id] = tuple(plan.emitter_tracks)


def describe(plan: wire.CapturePlan) -> str:
    """One line for the console: what the module is asked to follow."""
    tracks = ", ".join(str(t) for t in plan.emitter_tracks)
    if plan.mode == "only":
        return f"only emitter tracks {tracks}"
    return f"every emitter but tracks {tracks}" if tracks else "every emitter"
