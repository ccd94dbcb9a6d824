"""CPU time per dot frame of the module processes (from /proc) and of the host."""

from __future__ import annotations

import math
import os
import time
from pathlib import Path


def process_cpu_s(pid: int) -> float | None:
    """User + system CPU time (s) of a process, from /proc (an exited process not
    yet reaped still reports its total); None when it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class CpuMeter:
    """CPU time per dot frame of the modules and of the host, counted from each
    module's first dot frame (so its start-up and decode-ahead are left out)."""

    def __init__(self, procs: dict):
        self.procs = procs
        self.first: dict[int, float] = {}  # module -> its CPU s at its first frame
        self.last: dict[int, float] = {}
        self.frames: dict[int, int] = {}  # frames after the first
        self.sampled: dict[int, int] = {}  # frames counted at the last reading kept
        self.host0: float | None = None  # host CPU s at the first frame
        self.host_frames0 = 0  # frames received by then

    def on_frame(self, m: int, received: int) -> None:
        if self.host0 is None:
            self.host0 = time.process_time()
            self.host_frames0 = received
        if m in self.first:
            self.frames[m] += 1
            return
        cpu = process_cpu_s(self.procs[m].pid)
        if cpu is not None:
            self.first[m] = self.last[m] = cpu
            self.frames[m] = 0

    def sample(self) -> None:
        """Before the modules are polled (reaped): the last reading of each that is
        still streaming (a module past its last frame is freeing its decoded folder,
        which is not per-frame work)."""
        for m in self.first:
            if self.frames[m] == self.sampled.get(m):
                continue
            cpu = process_cpu_s(self.procs[m].pid)
            if cpu is not None:
                self.last[m] = cpu
                self.sampled[m] = self.frames[m]

    def per_frame_ms(self, received: int) -> tuple[float, float]:
        n = sum(self.frames.values())
        mod = sum(self.last[m] - self.first[m] for m in self.first)
        host_n = received - self.host_frames0
        host = time.process_time() - self.host0 if self.host0 is not None else math.nan
        return (
            1e3 * mod / n if n > 0 else math.nan,
            1e3 * host / host_n if host_n > 0 else math.nan,
        )
