"""`patterntrack replay`: run a recorded session through the SDK tracker."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from .cli import CommandError, UsageError
from .recordings import CaptureRun, DotLog, frame_files
from .session import PoseLoop, SessionError
from .track_common import Printer, add_output_options, peer_model, publish, start_server

# --speed recorded keeps the frames' spacing, but a gap longer than this (a pause in
# the recording, a module clock that jumped) or a step back in time is not waited for:
# the replay goes on with the next frame at once and counts the jump.
MAX_WAIT_S = 1.0


def register(sub) -> None:
    p = sub.add_parser(
        "replay",
        help="replay a dot log or a capture folder through the SDK tracker",
        description="Feed a dot log (.ptlog from `patterntrack record`) or a capture folder "
        "(run through the real patterntrackd detector and lifter) through the SDK tracker, "
        "at the recorded speed or as fast as possible; print poses, optionally serve them, "
        "and compare with the simulator's truth when the capture folder has it. Every "
        "frame is replayed at either speed. A damaged dot log (CRC errors, a cut tail) or "
        "a capture folder with unreadable frames is replayed as far as it is intact, the "
        "damage is printed and the exit status is 1 (unless --accept-damaged).",
    )
    p.add_argument("source", type=Path, help="dot log file (.ptlog) or capture folder")
    p.add_argument(
        "--speed",
        choices=["recorded", "full"],
        default="recorded",
        help="recorded: keep the frames' spacing (gaps over 1 s are not waited for); "
        "full: as fast as possible (default recorded)",
    )
    p.add_argument(
        "--accept-damaged",
        action="store_true",
        help="exit 0 after replaying a damaged recording (the damage is still printed)",
    )
    p.add_argument(
        "--daemon", type=Path, help="patterntrackd for capture folders (default: build/)"
    )
    p.add_argument(
        "--free-running",
        action="store_true",
        help="capture folders: run patterntrackd's passive lock (lock.emitters free-running), "
        "so every frame carries its lock label (not steered: a folder's frames stay sweeping)",
    )
    add_output_options(p, serve_default=False)
    p.set_defaults(func=run)


def _truth(folder: Path):
    """{position in the folder: {slot: T_viewer_projector 4x4}} of the simulated peers,
    from each frame's metadata (frames/NNNNNN.json); None without truth."""
    import json

    from patterntrack.capture import truth_peers

    out = {}
    for i, png in enumerate(frame_files(folder)):
        try:
            meta = json.loads(png.with_suffix(".json").read_text())
            peers = {}
            for tp in truth_peers(meta):
                if tp.role == "peer" and tp.slot is not None:
                    T = np.eye(4)
                    T[:3, :3], T[:3, 3] = tp.R, tp.t
                    peers[int(tp.slot)] = T
        except (OSError, ValueError, TypeError, KeyError, AttributeError):
            continue  # no truth for this frame
        out[i] = peers
    return out or None


class Pacer:
    """Sleeps so frames come out with their recorded spacing (seconds of their clock)."""

    def __init__(self) -> None:
        self.t0_rec: float | None = None
        self.t0_wall = 0.0
        self.last_t: float | None = None
        self.jumps = 0

    def wait(self, t: float) -> None:
        if self.last_t is not None and not 0.0 <= t - self.last_t <= MAX_WAIT_S:
            self.jumps += 1
            self.t0_rec = None  # re-anchor: go on at once from this frame
        self.last_t = t
        if self.t0_rec is None:
            self.t0_rec, self.t0_wall = t, time.monotonic()
            return
        wait = (t - self.t0_rec) - (time.monotonic() - self.t0_wall)
        if wait > 0:
            time.sleep(wait)


def run(args) -> int:
    model, T_dp = peer_model(args.peer_phone)
    src = args.source
    if not src.exists():
        raise CommandError(f"{src}: no such dot log or capture folder")
    if args.free_running and not src.is_dir():
        raise UsageError(
            "--free-running is for capture folders: a dot log holds the labels the module sent"
        )
    try:
        source = (
            CaptureRun(src, args.daemon, free_running=args.free_running)
            if src.is_dir()
            else DotLog(src)
        )
    except SessionError as e:
        raise CommandError(str(e)) from e
    truth = _truth(src) if src.is_dir() else None
    loop = PoseLoop(model, T_dp)
    server = start_server(args) if args.serve else None
    show = Printer(args.print_rate if args.speed == "recorded" else 0.0)
    pacer = Pacer() if args.speed == "recorded" else None
    errs: list[float] = []
    start = time.monotonic()
    try:
        for dots in source:
            if pacer is not None:
                pacer.wait(dots.t)
            for pose in loop.update(dots):
                show(pose)
                publish(server, pose, time.time())
                # The daemon numbers a folder's frames in order (bad ones too): the
                # sequence is the frame's index in the folder. The truth names peers by
                # slot, which a free-running module's frames do not use.
                peers = truth.get(dots.sequence, {}) if truth is not None else {}
                if pose.emitter_track is None and dots.slot in peers:
                    d = pose.T_ir_projector[:3, 3] - peers[dots.slot][:3, 3]
                    errs.append(float(np.linalg.norm(d)))
    except SessionError as e:
        raise CommandError(str(e)) from e
    finally:
        if server is not None:
            server.stop()
    took = time.monotonic() - start
    if loop.frames == 0:
        raise CommandError(f"{src} gave no dot frames")
    of = f" of {source.frames_expected}" if source.frames_expected is not None else ""
    print(
        f"replayed {loop.frames}{of} frames in {took:.2f} s ({loop.frames / max(took, 1e-9):.0f} "
        f"frames/s): {loop.poses} poses, {loop.misses} frames without a pose"
    )
    for why, n in sorted(loop.reasons.items(), key=lambda kv: -kv[1]):
        print(f"  no pose: {why} ({n} frames)")
    if split := loop.describe_split():
        print(split)
    if pacer is not None and pacer.jumps:
        print(f"  {pacer.jumps} gaps in the frames' clock over {MAX_WAIT_S:.0f} s (or backwards) "
              "were not waited for")  # fmt: skip
    if errs:
        e = np.asarray(errs) * 1000
        print(f"position error vs truth: median {np.median(e):.1f} mm, 90th percentile "
              f"{np.percentile(e, 90):.1f} mm over {len(e)} poses")  # fmt: skip
    if source.damage:
        what = "dot log" if isinstance(source, DotLog) else "capture folder"
        msg = f"{src}: damaged {what}: {source.damage.describe()}; the intact frames were replayed"
        if args.accept_damaged:
            print(f"warning: {msg}", file=sys.stderr)
            return 0
        raise CommandError(msg + " (--accept-damaged to exit 0)")
    return 0
