"""`patterntrack record`: write a session's dot frames to a dot log."""

from __future__ import annotations

import time
from pathlib import Path

from .cli import CommandError
from .live import open_sources, paired_records
from .progress import Progress
from .session import CaptureSource, SessionError, live_dots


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
    p.add_argument("--duration", type=float, help="stop after this many seconds")
    p.add_argument("--frames", type=int, help="stop after this many dot frames")
    p.add_argument("--force", action="store_true", help="overwrite an existing dot log")
    p.set_defaults(func=run)


def run(args) -> int:
    from patterntrack import wire

    if args.out.exists() and not args.force:
        raise CommandError(f"{args.out} exists; pass --force to overwrite it")
    if args.out.suffix != ".ptlog":
        print(f"note: {args.out} does not end in .ptlog")
    n = 0
    if args.capture:
        try:
            src = CaptureSource(args.capture, args.daemon)
            with open(args.out, "wb") as f, Progress(0, "recording") as bar:
                for dots in src:
                    # Re-encode the daemon's dots as wire dot frames.
                    q = int(wire.DotQuality.LIFTED)
                    fr = wire.make_dot_frame(
                        dots.module_id, dots.sequence, dots.pixels,
                        dots.points, quality=[q] * len(dots.points), slot=dots.slot,
                        exposure_start_ns=int(round(dots.t * 1e9)), flags=dots.flags,
                    )  # fmt: skip
                    f.write(wire.encode(dots.module_id, fr))
                    n += 1
                    bar.step()
                    if args.frames and n >= args.frames:
                        break
        except SessionError as e:
            raise CommandError(str(e)) from e
        print(f"recorded {n} dot frames from {args.capture} to {args.out}")
        return 0
    if args.duration is None and args.frames is None:
        print("recording until Ctrl-C")
    recs = paired_records(args.module)
    sources = open_sources(recs, args.link)
    end = time.monotonic() + (args.duration if args.duration else 1e12)
    try:
        with open(args.out, "wb") as f:
            while time.monotonic() < end and not (args.frames and n >= args.frames):
                for s in sources:
                    for dots in live_dots(s, 0.05):
                        f.write(dots.raw)
                        n += 1
                        if args.frames and n >= args.frames:
                            break
    except KeyboardInterrupt:
        pass
    finally:
        for s in sources:
            s.link.close()
    if n == 0:
        raise CommandError(
            "no dot frames arrived: check the modules are running (`patterntrack pair --scan`)"
        )
    print(f"recorded {n} dot frames to {args.out}")
    return 0
