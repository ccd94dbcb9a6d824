"""The host's receive loop of a tracking run, shared by both emitter models.

While the module processes run, each turn: read their CPU time, stop the run if one
failed, keep the modules' clocks in sync (a time sync request every SYNC_EARLY_S for
the first second, then every SYNC_S), let the run act (`before_poll`: send schedules,
end a bench window), hand every dot frame that arrived to the run's frame handler, and
redraw the live view every DRAW_S. One more turn after the last module exits takes
the datagrams still in the socket; the modules are stopped on the way out, whatever
happened.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from .cpu import CpuMeter
from .settings import DEVICE_ID_BASE
from .view import View, live_lines

SYNC_EARLY_S = 0.2  # s between time sync requests in the first second
SYNC_S = 1.0  # s between them afterwards
POLL_S = 0.02  # s one poll of the host's socket may wait
DRAW_S = 0.25  # s between redraws of the live view


class ReceiveLoop:
    """One tracking run's receive loop over `procs` ({device index: Popen}).

    `on_frame(m, module_id, frame, t_rx_ns)` handles one dot frame of device m's module
    and returns whether it counts as tracked (a frame of another run's source does not);
    `progress(loop, now)` is the live view's fraction done; `before_poll(loop, now)`
    returns False to end the run early. Per module, `sequences` holds every counted
    frame's (host monotonic s of arrival, sequence)."""

    def __init__(self, demo, procs: dict, pairs: dict, timeout_s: float):
        self.demo = demo
        self.procs = procs
        self.pairs = pairs
        self.timeout_s = timeout_s
        self.sequences: dict[int, list] = {m: [] for m in range(demo.n)}
        self.received = 0
        self.start = time.monotonic()
        self.cpu = CpuMeter(procs)

    def run(
        self,
        on_frame: Callable,
        progress: Callable,
        before_poll: Callable | None = None,
    ) -> None:
        from .. import modules

        demo = self.demo
        view = View()
        last_sync = last_draw = 0.0
        drained = False
        try:
            while time.monotonic() - self.start < self.timeout_s:
                self.cpu.sample()
                alive = any(p.poll() is None for p in self.procs.values())
                demo.processes.check(self.procs)
                now = time.monotonic()
                if now - last_sync > (SYNC_EARLY_S if now - self.start < 1 else SYNC_S):
                    demo.host.request_time_sync()
                    last_sync = now
                if before_poll is not None and before_poll(self, now) is False:
                    break
                for mid, fr, t_rx in demo.host.poll(POLL_S):
                    m = mid - DEVICE_ID_BASE
                    if 0 <= m < demo.n and on_frame(m, mid, fr, t_rx):
                        self.received += 1
                        self.cpu.on_frame(m, self.received)
                        self.sequences[m].append((t_rx * 1e-9, fr.sequence))
                if now - last_draw > DRAW_S or not alive:
                    last_draw = now
                    lines = live_lines(self.pairs, self.received, progress(self, now), self.start)
                    view.draw(lines, force=not alive)
                if not alive and not drained:
                    drained = True  # one more turn to take the last datagrams
                elif not alive:
                    break
        finally:
            for p in self.procs.values():
                modules.stop(p)

    def result(self) -> dict:
        """The tracking phase's common keys (summary)."""
        module_ms, host_ms = self.cpu.per_frame_ms(self.received)
        return {
            "pairs": self.pairs,
            "sequences": self.sequences,
            "received": self.received,
            "elapsed": time.monotonic() - self.start,
            "module_cpu_ms": module_ms,
            "host_cpu_ms": host_ms,
        }
