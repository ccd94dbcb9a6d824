"""Calling the PatternTrack SDK directly from a Python app.

Receives a module's dot frames (wire protocol) over UDP, or reads them from a dot log
written by `patterntrack record`, and estimates each peer's pose with one
`patterntrack.Tracker` per peer: per emitter slot, or per emitter track when the module
labels its frames (free-running emitters; `patterntrack.links.emission_dots` picks the
dots of one emission). Poses are the peer projector's pose in the module's IR camera
frame (x right, y down, z forward, metres): x_ir = R @ x_projector + t.

    python host-tools/examples/sdk_direct.py --udp 9750      # live: module sends here
    python host-tools/examples/sdk_direct.py --log s.ptlog   # a recording

Only paired modules should be trusted in a real app (see `patterntrack pair`); this
example accepts any module.
"""

from __future__ import annotations

import argparse
import itertools
import socket
from collections.abc import Iterator

import numpy as np
import patterntrack as pt
from patterntrack import wire
from patterntrack.links import emission_dots


def frames_from_udp(port: int) -> Iterator[wire.DotFrame]:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("0.0.0.0", port))
    while True:
        data, _ = sock.recvfrom(65536)
        err, msg = wire.try_decode(data)  # never raises on bad bytes
        if msg is not None and msg.type == wire.MsgType.DOT_FRAME:
            yield msg.payload


def frames_from_log(path: str) -> Iterator[wire.DotFrame]:
    deframer = wire.Deframer()  # a dot log is the stream-link format
    with open(path, "rb") as f:
        while chunk := f.read(65536):
            for data in deframer.feed(chunk):
                err, msg = wire.try_decode(data)
                if msg is not None and msg.type == wire.MsgType.DOT_FRAME:
                    yield msg.payload


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--udp", type=int, help="UDP port the module sends to")
    src.add_argument("--log", help="dot log (.ptlog) from `patterntrack record`")
    ap.add_argument("--frames", type=int, default=0, help="stop after N frames (0 = never)")
    args = ap.parse_args()

    model = pt.PatternModel.builtin("iphone-lidar")
    trackers: dict[tuple[int, str], pt.Tracker] = {}  # one per (module, peer)
    frames = frames_from_udp(args.udp) if args.udp else frames_from_log(args.log)
    for f in itertools.islice(frames, args.frames or None):
        lifted = (np.asarray(f.quality) & int(wire.DotQuality.LIFTED)) != 0
        points = np.asarray(f.points, dtype=np.float64).reshape(-1, 3)[lifted]  # metres, IR
        # A module locked on to free-running emitters labels its frames (f.lock): feed only
        # the dots of one emission, keyed by its emitter track, with the module's timing
        # label. An unlabelled frame (emitters in host slots) keeps every dot.
        sel = emission_dots(f.lock, np.asarray(f.dot_bands)[lifted])
        points = points[sel.keep]
        if len(points) < 4:
            continue
        peer = f"slot {f.slot}" if sel.emitter is None else f"emitter {sel.emitter}"
        key = (f.module_id, peer)
        if key not in trackers:
            trackers[key] = pt.Tracker(model)
        est = trackers[key].update(points, f.exposure_start_ns * 1e-9, timing=sel.timing)
        if est.ok:
            x, y, z = est.t
            print(f"module {f.module_id:016x} {peer} frame {f.sequence}: "
                  f"projector at ({x:+.3f}, {y:+.3f}, {z:+.3f}) m, "
                  f"{est.inliers} dots, rms {est.rms * 1000:.1f} mm")  # fmt: skip


if __name__ == "__main__":
    main()
