"""ARKit duty cycling for rooms too crowded for timing alone.

A module's passive lock shares its 30 FPS among the peers it sees, and pulses of many
phones collide: with eight phones timing alone catches most peers less than once a
second (docs/emitter-lock.md, bench section 3). The only control an app has over its
phone's LiDAR emitter is running or pausing its ARKit session, which takes effect
seconds later. ``DutyCycle`` plans that: the phones split into groups of at most
``max_running`` (phone i of the list in group i % groups), and group g runs its
session in slots g, g + groups, ... of ``slot_s`` seconds; the rest pause. Requests go
out ``ask_ahead_s`` before each slot boundary, the pause/resume latency expected. With
no more phones than ``max_running`` every session simply runs.

The host sends each request to the phone as an ``emitter`` reply on the phone stream
(``patterntrack_cli.phone_stream``). The simulator figures of this rule are section 4
of ``pt_emitter_lock_bench``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence


class DutyCycle:
    def __init__(
        self,
        phones: Sequence[str],
        max_running: int = 3,
        slot_s: float = 6.0,
        ask_ahead_s: float = 1.5,
    ) -> None:
        if max_running < 1:
            raise ValueError("max_running must be at least 1")
        if not slot_s > ask_ahead_s >= 0:
            raise ValueError("slot_s must be longer than ask_ahead_s, which is >= 0")
        if len(set(phones)) != len(phones):
            raise ValueError("phone names must be unique")
        self.phones = list(phones)
        self.slot_s = slot_s
        self.ask_ahead_s = ask_ahead_s
        n_groups = max(1, math.ceil(len(self.phones) / max_running))
        self.groups = [self.phones[g::n_groups] for g in range(n_groups)]
        self._asked: dict[str, bool] = {}

    @property
    def needed(self) -> bool:
        """More phones than may emit at once: sessions are paused in turn."""
        return len(self.groups) > 1

    def running(self, t_s: float) -> set[str]:
        """The phones whose sessions should run at `t_s` (seconds on the plan's clock)."""
        return set(self.groups[math.floor(t_s / self.slot_s) % len(self.groups)])

    def requests(self, t_s: float) -> list[tuple[str, bool]]:
        """(phone, run) to ask for now: what the plan wants `ask_ahead_s` from now and
        was not asked for before (every phone on the first call)."""
        wanted = self.running(t_s + self.ask_ahead_s)
        out = []
        for p in self.phones:
            run = p in wanted
            if self._asked.get(p) != run:
                self._asked[p] = run
                out.append((p, run))
        return out
