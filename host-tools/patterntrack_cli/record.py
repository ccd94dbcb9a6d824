"""`patterntrack record`: write a session's dot frames to a dot log."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from .cli import CommandError, UsageError
from .live import open_sources, paired_records
from .progress import Progress
from .recordings import CaptureRun
from .session import SessionError, live_dots


def register(sub) -> None:
    p = sub.add_parser(
        "record",
        help="record dot frames from paired modules (or a capture folder) to a dot log",
        description="Write every dot frame as its wire message, back to back (the stream-link "
        "format of sdk/wire/PROTOCOL.md), to a dot log that `patterntrack replay` reads. "
        "Live from paired modules, or from a capture folder run through the real "
        "patterntrackd detector and lifter.",
    )
    p.add_argument("-o", "--out", type=Path, required=True, help="dot log to write (.ptlog)")
    p.add_argument("--module", action="append", help="paired module id (repeat; default all)")
    p.add_argument("--link", help="override the pairing's link, e.g. udp://0.0.0.0:9750")
    p.add_argument(
        "--capture", type=Path, help="record a capture folder's frames instead of live modules"
    )
    p.add_argument("--daemon", type=Path, help="patterntrackd for --capture (default: build/)")
    p.add_argument(
        "--free-running",
        action="store_true",
        help="capture folders: run patterntrackd's passive lock (lock.emitters free-running), "
        "so every frame carries its lock label (not steered: a folder's frames stay sweeping)",
    )
    p.add_argument("--duration", type=float, help="stop after this many seconds")
    p.add_argument("--frames", type=int, help="stop after this many dot frames")
    p.add_argument("--force", action="store_true", help="overwrite an existing dot log")
    p.set_defaults(func=run)


def _check_out(out: Path, force: bool) -> None:
    if out.is_dir():
        raise CommandError(
            f"{out} is a folder: give the dot log's file name, e.g. {out / 'session.ptlog'}"
        )
    if not out.parent.is_dir():
        raise CommandError(f"{out.parent}: no such folder; create it first or choose another -o")
    if out.exists() and not force:
        raise CommandError(f"{out} exists; pass --force to overwrite it")


class LogWriter:
    """Writes a dot log under a temporary name beside `out` and renames it into place
    only when something was recorded: a failed recording leaves nothing behind (and an
    existing log is replaced only by a complete new one)."""

    def __init__(self, out: Path):
        self.out = out
        self.tmp = out.with_name(f".{out.name}.partial")
        try:
            self.f = open(self.tmp, "wb")
        except OSError as e:
            raise CommandError(f"cannot write {out}: {e.strerror}") from None
        self.frames = 0

    def write(self, raw: bytes) -> None:
        try:
            self.f.write(raw)
        except OSError as e:
            raise CommandError(f"writing {self.out} failed: {e.strerror}") from None
        self.frames += 1

    def finish(self, keep: bool) -> None:
        self.f.close()
        if keep and self.frames:
            self.tmp.replace(self.out)
        else:
            self.tmp.unlink(missing_ok=True)


def run(args) -> int:
    if args.free_running and not args.capture:
        raise UsageError(
            "--free-running is for --capture folders: a live module runs its lock as its "
            "own config says (lock.emitters)"
        )
    _check_out(args.out, args.force)
    if args.out.suffix != ".ptlog":
        print(f"note: {args.out} does not end in .ptlog")
    if args.capture:
        return _record_capture(args)
    if args.duration is None and args.frames is None:
        print("recording until Ctrl-C")
    recs = paired_records(args.module)
    sources = open_sources(recs, args.link)
    end = time.monotonic() + (args.duration if args.duration else 1e12)
    log = LogWriter(args.out)
    try:
        while time.monotonic() < end and not (args.frames and log.frames >= args.frames):
            for s in sources:
                for dots in live_dots(s, 0.05):
                    log.write(dots.raw)  # the module's message as received
                    if args.frames and log.frames >= args.frames:
                        break
    except KeyboardInterrupt:
        pass
    finally:
        log.finish(keep=True)
        for s in sources:
            s.link.close()
    if log.frames == 0:
        raise CommandError(
            "no dot frames arrived (nothing written): check the modules are running "
            "(`patterntrack pair --scan`)"
        )
    print(f"recorded {log.frames} dot frames to {args.out}")
    return 0


def _record_capture(args) -> int:
    try:
        src = CaptureRun(args.capture, args.daemon, free_running=args.free_running)
    except SessionError as e:
        raise CommandError(str(e)) from e
    log = LogWriter(args.out)
    ok = False
    try:
        with Progress(0, "recording") as bar:
            for dots in src:
                log.write(dots.raw)  # every dot as the module sends it (sdk/wire)
                bar.step()
                if args.frames and log.frames >= args.frames:
                    break
        ok = True
    except SessionError as e:
        raise CommandError(f"{e} (nothing written)") from e
    finally:
        log.finish(keep=ok)
    if log.frames == 0:
        raise CommandError(f"{args.capture} gave no dot frames (nothing written)")
    print(f"recorded {log.frames} dot frames from {args.capture} to {args.out}")
    if src.damage:
        print(f"warning: {args.capture}: {src.damage.describe()}; the log holds the other frames",
              file=sys.stderr)  # fmt: skip
    return 0
