"""The live terminal view while the demo tracks."""

from __future__ import annotations

import math
import sys
import time

import numpy as np

from .scene import device_name


class View:
    """Live terminal view: redraws in place on a terminal, prints a line a second
    otherwise."""

    def __init__(self, stream=None):
        self.stream = stream or sys.stdout
        self.tty = self.stream.isatty()
        self.lines = 0
        self.last_plain = 0.0

    def draw(self, lines: list[str], force: bool = False) -> None:
        if self.tty:
            if self.lines:
                self.stream.write(f"\x1b[{self.lines}F")
            for ln in lines:
                self.stream.write("\x1b[2K" + ln + "\n")
            self.lines = len(lines)
            self.stream.flush()
        elif force or time.monotonic() - self.last_plain >= 2.0:
            self.last_plain = time.monotonic()
            self.stream.write("\n".join(lines) + "\n")
            self.stream.flush()


def _bar(frac: float, width: int = 30) -> str:
    k = int(round(max(0.0, min(1.0, frac)) * width))
    return "[" + "#" * k + "." * (width - k) + f"] {100 * frac:5.1f} %"


def _fmt_cm(x: float) -> str:
    return "  -   " if not math.isfinite(x) else f"{100 * x:5.2f}"


def live_lines(pairs, received: int, progress: float, start: float) -> list[str]:
    """The live view's lines: progress, then per pair its last position, recent errors,
    frame rate and latency."""
    el = time.monotonic() - start
    lines = [
        f"tracking {_bar(progress)}  {received} dot frames  {el:5.1f} s",
        "  module  sees     position in module frame (m)     err cm  err deg   FPS   latency ms",
    ]
    for (m, p), pr in sorted(pairs.items()):
        if not pr.times:
            lines.append(f"  {device_name(m)} {device_name(p)}   waiting")
            continue
        pos = (
            "    (no estimate yet)      "
            if pr.last_position is None
            else "({:+.3f}, {:+.3f}, {:+.3f})".format(*pr.last_position)
        )
        recent, recent_a = (e[np.isfinite(e)] for e in pr.errors(last=15))
        arr = pr.arrivals[-31:]
        fps = (len(arr) - 1) / (arr[-1] - arr[0]) if len(arr) > 1 and arr[-1] > arr[0] else 0.0
        recent_lat = [x for x in pr.latency_s[-30:] if math.isfinite(x)]
        lat = np.median(recent_lat) * 1e3 if recent_lat else math.nan
        ang = np.degrees(np.mean(recent_a)) if len(recent_a) else math.nan
        lines.append(
            f"  {device_name(m)} {device_name(p)}  {pos:>28s}   "
            f"{_fmt_cm(np.mean(recent) if len(recent) else math.nan)}  "
            f"{ang:6.2f}  {fps:5.1f}  {lat:7.2f}"
        )
    return lines
