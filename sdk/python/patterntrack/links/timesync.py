"""Host side of time sync: four-timestamp exchanges over a link into wire.ClockSync."""

from __future__ import annotations

import time

from .. import wire
from .base import Link, Received

MAX_PENDING = 64  # requests kept waiting for their answer, per module


class TimeSyncClient:
    """Runs exchanges with one module and keeps its clock estimate.

    t1 is taken right before the request is sent and t4 when the response's bytes
    arrived (Received.host_rx_ns), both time.monotonic_ns(). The estimate's stated error
    (ClockSync) covers any asymmetry between the two directions of the link."""

    def __init__(self, link: Link, module_id: int, sync: wire.ClockSync | None = None) -> None:
        self.link = link
        self.module_id = module_id
        self.sync = sync if sync is not None else wire.ClockSync()
        self._next_id = 1
        self._pending: dict[int, int] = {}  # request id -> t1 of requests not answered
        self.lost = 0

    def request(self) -> int:
        """Send one request without waiting; its response goes to answer(). Returns its id."""
        rid = self._next_id
        self._next_id = (self._next_id + 1) & 0xFFFFFFFF or 1
        t1 = time.monotonic_ns()
        self._pending[rid] = t1
        if len(self._pending) > MAX_PENDING:  # a module that went away: forget the oldest
            del self._pending[next(iter(self._pending))]
        self.link.send(wire.encode(self.module_id, wire.TimeSyncRequest(rid, t1)), self.module_id)
        return rid

    def answer(self, r: Received) -> bool:
        """Take a TimeSyncResponse of this module: True when it answered a pending
        request and the exchange was causal (then the estimate has it)."""
        p = r.payload
        if self._pending.pop(p.request_id, None) != p.t1_host_ns:
            return False  # not ours, answered twice, or from an earlier session
        return self.sync.add(p.t1_host_ns, p.t2_module_ns, p.t3_module_ns, r.host_rx_ns)

    def exchange(self, timeout: float = 0.5) -> bool:
        """One exchange; False when no answer came within timeout or it was not causal."""
        rid = self.request()
        r = self.link.wait_for(
            lambda m: (
                m.module_id == self.module_id
                and m.type == wire.MsgType.TIME_SYNC_RESPONSE
                and m.payload.request_id == rid
            ),
            timeout,
        )
        if r is None:
            self._pending.pop(rid, None)
            self.lost += 1
            return False
        return self.answer(r)

    def run(self, n: int, interval: float = 0.0, timeout: float = 0.5) -> int:
        """n exchanges `interval` s apart; returns how many succeeded."""
        ok = 0
        for i in range(n):
            ok += self.exchange(timeout)
            if interval and i + 1 < n:
                time.sleep(interval)
        return ok

    @property
    def estimate(self) -> wire.ClockEstimate:
        return self.sync.estimate

    def to_host(self, module_ns: int) -> tuple[int, float]:
        """(host ns, error bound ns) of a module timestamp."""
        return self.sync.module_to_host(module_ns)

    def frame_time(self, frame: wire.DotFrame, row: float = 0.0) -> tuple[int, float]:
        return wire.frame_host_time(frame, self.sync, row)
