"""Soak benchmark: two modules and a host on loopback UDP with injected faults.

Two real patterntrackd processes (the sim source looping a simulated capture folder at
--fps, each with its own module id) send to one host, the SDK's UdpLink, for --seconds
(default 120). On the way the harness injects, at fixed fractions of the run:

  garbage   a burst of random datagrams to the host's port and to module B's port
  kill      module A killed (SIGKILL) and started again 3 s later
  host      the host closed for 2 s and opened again on the same port
  stall     the host stops reading for 4 s (its receive buffer is kept small so that
            the stall overflows it and the kernel drops datagrams)

Every dot frame a module numbered but the host did not receive is a loss. The report
says where each loss was counted: by the module (bad frames and frames its source
skipped, from its exit line or, for the killed process, its last Status; link drops),
by the host (the socket's kernel drop count, decode errors), or by the harness as a
fault window (frames due while the host was closed or up to 0.3 s before, frames of the
killed process after its last Status). Frames missing during a stall (and the 1 s the
host needs to drain its buffer after it) must be covered by the kernel's drop count.
It fails (exit 1) if any loss is counted nowhere, if a daemon did not
exit 0 on SIGTERM, or if a garbage datagram was taken as a message. The simulator
stands in for camera and scene; every figure is from this loopback run.

    .venv/bin/python firmware/bench/soak.py [--seconds 120] [--out docs/soak.md]
"""

from __future__ import annotations

import argparse
import json
import os
import random
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from patterntrack import wire
from patterntrack.links.udp import UdpLink

ROOT = Path(__file__).resolve().parents[2]
STOPPED = re.compile(
    r"stopped: (\d+) frames, (\d+) bad, (\d+) not processed, (\d+) skipped in the sequence"
    r" \(lost or bad\), (\d+) frames to the link, (\d+) messages sent, (\d+) dropped"
)
HOST_BUFFER = 256 << 10  # bytes asked for the host socket: small, so the stall overflows
# A frame is sent a little after it is due (its exposure time): one due this long before
# the host closed may still meet the closed port; after a stall the full buffer keeps
# dropping until the host has drained it.
CLOSE_MARGIN_NS = 300_000_000
STALL_DRAIN_NS = 1_000_000_000


@dataclass
class Incarnation:
    """One patterntrackd process as the host saw it."""

    name: str
    module_id: int
    proc: subprocess.Popen
    log: Path
    started_ns: int
    killed_ns: int | None = None
    port: int | None = None
    frames: dict[int, int] = field(default_factory=dict)  # sequence -> exposure start ns
    last_status: tuple[int, int, int] | None = None  # captured, dropped, max sequence then
    exit_code: int | None = None


def find_daemon(explicit: str | None) -> Path:
    cands = [Path(explicit)] if explicit else []
    cands += [ROOT / "build" / b / "firmware" / "patterntrackd" for b in ("release", "check")]
    for c in cands:
        if c.is_file() and os.access(c, os.X_OK):
            return c
    sys.exit("soak: no patterntrackd (scripts/build.sh release, or --daemon PATH)")


def simulate(folder: Path, frames: int, seed: int) -> None:
    from patterntrack_cli import simulate as sim_cmd

    parser = argparse.ArgumentParser(prog="patterntrack")
    sim_cmd.register(parser.add_subparsers(dest="command"))
    argv = ["simulate", "--scene", "table", "--frames", str(frames), "--seed", str(seed)]
    a = parser.parse_args([*argv, "--out", str(folder)])
    if a.func(a) != 0:
        sys.exit("soak: simulate failed")


class Harness:
    def __init__(self, args, work: Path) -> None:
        self.args = args
        self.work = work
        self.daemon = find_daemon(args.daemon)
        self.folder = work / "capture"
        simulate(self.folder, args.frames, args.seed)
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        probe.bind(("127.0.0.1", 0))
        self.port = probe.getsockname()[1]
        probe.close()
        self.host: UdpLink | None = None
        self.host_stats: dict[str, int] = {}
        self.host_down: list[tuple[int, int]] = []
        self.stalls: list[tuple[int, int]] = []
        self.events: list[tuple[float, str]] = []
        self.incarnations: list[Incarnation] = []
        self.t0 = time.monotonic_ns()
        self.garbage_sent = 0
        self.garbage_drops = 0  # host socket drops during the garbage burst
        self.open_host()

    def note(self, what: str) -> None:
        self.events.append(((time.monotonic_ns() - self.t0) * 1e-9, what))

    def open_host(self) -> None:
        self.host = UdpLink("127.0.0.1", self.port, accept_any=True, receive_buffer=HOST_BUFFER)

    def close_host(self) -> None:
        for k, v in self.host.stats.items():
            self.host_stats[k] = self.host_stats.get(k, 0) + v
        self.host.close()
        self.host = None

    def start_module(self, name: str, module_id: int) -> Incarnation:
        cfg = self.work / f"{name}.json"
        cfg.write_text(
            json.dumps(
                {
                    "module_id": module_id,
                    "status_period_ms": 1000,
                    "sim": {"dir": str(self.folder), "fps": self.args.fps},
                }
            )
        )
        n = sum(1 for i in self.incarnations if i.module_id == module_id) + 1
        log = self.work / f"{name}{n}.log"
        argv = [
            str(self.daemon),
            "--source",
            "sim",
            "--link",
            f"udp://127.0.0.1:{self.port}",
            "--config",
            str(cfg),
        ]
        with open(log, "wb") as f:
            proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=f, stderr=f)
        inc = Incarnation(f"{name}{n}", module_id, proc, log, time.monotonic_ns())
        self.incarnations.append(inc)
        self.note(f"module {inc.name} started (pid {proc.pid})")
        return inc

    def live(self, module_id: int) -> Incarnation | None:
        for inc in reversed(self.incarnations):
            if inc.module_id == module_id and inc.killed_ns is None and inc.exit_code is None:
                return inc
        return None

    def pump(self, seconds: float) -> None:
        """Host work for `seconds`: receive, book frames and status by sender."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            r = self.host.recv(timeout=min(0.05, max(0.0, end - time.monotonic())))
            if r is None:
                continue
            port = r.source[1]
            inc = next((i for i in self.incarnations if i.port == port), None)
            if inc is None:
                inc = self.live(r.module_id)
                if inc is None or inc.port is not None:
                    continue
                inc.port = port
            if r.type == wire.MsgType.DOT_FRAME:
                inc.frames[r.payload.sequence] = r.payload.exposure_start_ns
            elif r.type == wire.MsgType.STATUS:
                top = max(inc.frames) if inc.frames else -1
                inc.last_status = (r.payload.frames_captured, r.payload.frames_dropped, top)

    def idle(self, seconds: float) -> None:
        """Not reading at all (a stalled host)."""
        time.sleep(seconds)

    def garbage(self, count: int, send) -> None:
        """count random datagrams through send(bytes), paced in batches so that the
        receiver keeps up (garbage the kernel drops would blur the frame accounting)."""
        rng = random.Random(self.args.seed)
        for i in range(count):
            payload = rng.randbytes(rng.randrange(1, 1500))
            if rng.random() < 0.5:  # half of them start like a message
                payload = b"PT\x01" + payload
            send(payload)
            if i % 50 == 49:
                self.pump(0.01)

    def stop_all(self) -> None:
        for inc in self.incarnations:
            if inc.exit_code is None and inc.killed_ns is None:
                inc.proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and any(i.proc.poll() is None for i in self.incarnations):
            self.pump(0.1)
        for inc in self.incarnations:
            if inc.proc.poll() is None:
                inc.proc.kill()
            inc.exit_code = inc.proc.wait()

    def run(self) -> None:
        T = self.args.seconds
        a = self.start_module("A", 0xA001)
        self.start_module("B", 0xB002)
        at = {"garbage": 0.15 * T, "kill": 0.30 * T, "host": 0.50 * T, "stall": 0.70 * T}
        done: set[str] = set()
        start = time.monotonic()
        while (elapsed := time.monotonic() - start) < T:
            due = [k for k, t in at.items() if k not in done and elapsed >= t]
            for k in due:
                done.add(k)
                getattr(self, f"fault_{k}")(a)
            self.pump(0.1)
        self.note("stopping the modules (SIGTERM)")
        self.stop_all()
        self.close_host()

    def fault_garbage(self, _a) -> None:
        n = self.args.garbage
        drops0 = self.host.stats.get("socket_drops", 0)
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.garbage(n, lambda d: s.sendto(d, ("127.0.0.1", self.port)))
        s.close()
        self.garbage_sent += n
        # To module B from the host's own socket (its connected socket takes no other).
        self.garbage(n, lambda d: self.host.send(d, 0xB002))
        self.pump(0.2)
        self.garbage_drops += self.host.stats.get("socket_drops", 0) - drops0
        self.note(f"garbage: {n} datagrams to the host, {n} from the host to module B")

    def fault_kill(self, a: Incarnation) -> None:
        a.proc.kill()
        a.killed_ns = time.monotonic_ns()
        a.exit_code = a.proc.wait()
        self.note(f"module {a.name} killed (SIGKILL)")
        self.pump(3.0)
        self.start_module("A", 0xA001)

    def fault_host(self, _a) -> None:
        t = time.monotonic_ns()
        self.close_host()
        self.note("host closed")
        time.sleep(2.0)
        self.open_host()
        self.host_down.append((t - CLOSE_MARGIN_NS, time.monotonic_ns()))
        self.note("host open again")

    def fault_stall(self, _a) -> None:
        t = time.monotonic_ns()
        self.note("host stalls (not reading)")
        self.idle(4.0)
        self.stalls.append((t, time.monotonic_ns() + STALL_DRAIN_NS))
        self.note("host reads again")


def missing_in(frames: dict[int, int], count: int) -> list[tuple[int, int | None]]:
    """Sequences 0..count-1 not received, each with its estimated exposure time (ns)."""
    have = sorted(s for s in frames if s < count)
    out = []
    for s in range(count):
        if s in frames:
            continue
        before = [x for x in have if x < s][-1:]
        after = [x for x in have if x > s][:1]
        t = None
        if before and after:
            b, c = before[0], after[0]
            t = frames[b] + (frames[c] - frames[b]) * (s - b) // (c - b)
        out.append((s, t))
    return out


def account(h: Harness) -> tuple[list[dict], dict, bool]:
    rows, ok = [], True
    in_window = lambda t, ws: t is not None and any(a <= t <= b for a, b in ws)  # noqa: E731
    uncounted_total = 0
    for inc in h.incarnations:
        text = inc.log.read_text(errors="replace")
        m = list(STOPPED.finditer(text))
        row = {
            "process": inc.name,
            "module": f"{inc.module_id:x}",
            "exit": inc.exit_code,
            "received": len(inc.frames),
        }
        if inc.killed_ns is None:
            if not m or inc.exit_code != 0:
                ok = False
                row["note"] = "no clean exit line"
                rows.append(row)
                continue
            cap, bad, unproc, skipped, _to_link, _sent, dropped = map(int, m[-1].groups())
            numbered = cap + skipped  # sequences up to the last frame read
            module_counted = skipped + unproc + dropped
            after_report: list[int] = []
            row.update(source="exit line", numbered=numbered, captured=cap, bad=bad)
        else:
            if inc.last_status is None:
                ok = False
                row["note"] = "killed before its first status"
                rows.append(row)
                continue
            cap, dropped, top = inc.last_status
            numbered = top + 1
            module_counted = (numbered - cap) + dropped
            tail = sorted(s for s in inc.frames if s > top)
            after_report = (
                [s for s in range(numbered, tail[-1] + 1) if s not in inc.frames] if tail else []
            )
            row.update(source="last status", numbered=numbered, captured=cap, bad="-")
        missing = missing_in(inc.frames, numbered)
        host_down = sum(1 for _, t in missing if in_window(t, h.host_down))
        stalled = sum(1 for _, t in missing if in_window(t, h.stalls))
        rest = len(missing) - host_down - stalled
        unexplained = max(0, rest - module_counted)
        row.update(
            missing=len(missing),
            by_module=module_counted,
            link_dropped=dropped,
            host_down=host_down,
            during_stall=stalled,
            kill_tail=len(after_report),
            not_module=unexplained,
        )
        rows.append(row)
        uncounted_total += unexplained
    drops = h.host_stats.get("socket_drops", 0)
    stall_missing = sum(r.get("during_stall", 0) for r in rows)
    # Losses not explained by a module must be covered by the host's kernel drop count
    # (not counting drops during the garbage burst: those may have been garbage).
    uncounted = max(0, uncounted_total + stall_missing - (drops - h.garbage_drops))
    host = {
        "garbage_sent_to_host": h.garbage_sent,
        "decode_errors": h.host_stats.get("decode_errors", 0),
        "socket_drops": drops,
        "socket_drops_during_garbage": h.garbage_drops,
        "sessions": h.host_stats.get("sessions", 0),
        "uncounted_losses": uncounted,
    }
    if uncounted > 0 or host["decode_errors"] < h.garbage_sent - h.garbage_drops:
        ok = False
    return rows, host, ok


def rate_limited_lines(h: Harness) -> tuple[int, int]:
    b = [i for i in h.incarnations if i.module_id == 0xB002][0]
    text = b.log.read_text(errors="replace")
    return text.count("undecodable host message"), text.count("suppressed")


def report(h: Harness, rows, host, ok, argv) -> str:
    lines = [
        f"`{' '.join(argv)}`",
        "",
        f"Loopback UDP, two simulated modules (sim source, {h.args.frames}-frame folder "
        f"looping at {h.args.fps} fps), {h.args.seconds:g} s, host receive buffer "
        f"{HOST_BUFFER >> 10} KiB. Simulator figures from one run on this machine.",
        "",
        "| t (s) | event |",
        "|---|---|",
    ]
    lines += [f"| {t:.1f} | {e} |" for t, e in h.events]
    keys = [
        "process",
        "module",
        "exit",
        "source",
        "numbered",
        "captured",
        "received",
        "missing",
        "by_module",
        "link_dropped",
        "host_down",
        "during_stall",
        "kill_tail",
        "not_module",
    ]
    heads = [
        "process",
        "module id",
        "exit",
        "counts from",
        "numbered",
        "captured",
        "received",
        "missing",
        "counted by module",
        "of which link drops",
        "host closed",
        "during stall",
        "after last status (killed)",
        "left for host",
    ]
    lines += ["", "| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
    for r in rows:
        lines.append("| " + " | ".join(str(r.get(k, "-")) for k in keys) + " |")
    und, sup = rate_limited_lines(h)
    lines += [
        "",
        "Host: " + ", ".join(f"{k} {v}" for k, v in host.items()) + ".",
        f"Module B logged {und} full lines for the {h.args.garbage} garbage datagrams "
        f"sent to it, and {sup} 'suppressed' summary lines.",
        "",
        "Verdict: "
        + (
            "every loss was counted"
            if ok
            else "FAILED: losses counted nowhere or a process did not stop cleanly"
        ),
    ]
    return "\n".join(lines) + "\n"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=120.0)
    p.add_argument("--fps", type=float, default=30.0)
    p.add_argument("--frames", type=int, default=20, help="frames of the simulated folder")
    p.add_argument("--garbage", type=int, default=3000, help="datagrams per garbage burst")
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--daemon", help="patterntrackd (default: build/release, else build/check)")
    p.add_argument("--out", type=Path, help="also write the report (Markdown) here")
    args = p.parse_args()
    work = Path(tempfile.mkdtemp(prefix="pt_soak_"))
    try:
        h = Harness(args, work)
        try:
            h.run()
        finally:
            for inc in h.incarnations:
                if inc.proc.poll() is None:
                    inc.proc.kill()
                    inc.proc.wait()
        rows, host, ok = account(h)
        text = report(h, rows, host, ok, ["firmware/bench/soak.py", *sys.argv[1:]])
        print(text)
        if args.out:
            args.out.write_text(text)
        return 0 if ok else 1
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
