"""Recorded sessions as dot-frame sources for `replay` and `record`, with what was lost
on the way counted and reported (never skipped without a word).

  - `DotLog`: a dot log (`.ptlog`): wire messages back to back, exactly the stream-link
    format (sdk/wire/PROTOCOL.md). Counts messages failing their CRC, bytes skipped
    between messages, messages that do not decode, and a cut tail (a message begun
    but not finished at the end of the file).
  - `CaptureRun`: a capture folder run through the real `patterntrackd`
    (`--source file:DIR --link jsonl:-`), which detects and lifts the dots. Its output
    is read by a thread into memory as fast as the daemon writes it, so a slow
    consumer (paced replay) never makes the daemon drop frames; its warnings (bad
    frames) are passed on to our stderr as they come. Each frame is rebuilt as the
    wire dot frame the module would send: every dot with its centroid, intensity,
    area, quality bits and (when lifted) 3D point, and the lock label when the
    daemon ran its passive lock (`free_running`: capture folders are not steered,
    so their frames are "sweeping", but their bands are labelled), so a recording
    holds what the module sent.

Both yield `session.Dots` whose `raw` is the frame's wire message.
"""

from __future__ import annotations

import json
import queue
import subprocess
import sys
import tempfile
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from patterntrack import wire

from .session import Dots, SessionError, find_native_daemon, frame_dots


@dataclass
class Damage:
    """What a source could not deliver; all zero for an intact recording."""

    crc_errors: int = 0  # stream messages whose CRC did not match
    skipped_bytes: int = 0  # bytes between messages that belong to none
    undecodable: int = 0  # messages with a good CRC that do not decode
    truncated_bytes: int = 0  # a message cut off by the end of the file
    bad_frames: int = 0  # capture-folder frames the daemon could not read

    def __bool__(self) -> bool:
        return any(vars(self).values())

    def describe(self) -> str:
        parts = []
        if self.crc_errors:
            parts.append(f"{self.crc_errors} messages failed their CRC")
        if self.undecodable:
            parts.append(f"{self.undecodable} messages did not decode")
        if self.skipped_bytes:
            parts.append(f"{self.skipped_bytes} bytes between messages were skipped")
        if self.truncated_bytes:
            parts.append(f"the last {self.truncated_bytes} bytes are a cut-off message")
        if self.bad_frames:
            parts.append(
                f"{self.bad_frames} frames could not be read (patterntrackd's warnings above)"
            )
        return "; ".join(parts)


class DotLog:
    """Dot frames of a dot log, timed by each module's exposure clock (seconds)."""

    def __init__(self, path: Path):
        self.path = path
        try:
            self.data = path.read_bytes()
        except OSError as e:
            raise SessionError(f"cannot read dot log {path}: {e.strerror}") from None
        self.damage = Damage()
        self.frames_expected: int | None = None  # a dot log does not say how many it held

    def __iter__(self) -> Iterator[Dots]:
        d = wire.Deframer()
        found = False
        for i in range(0, len(self.data), 65536):
            for msg_bytes in d.feed(self.data[i : i + 65536]):
                err, msg = wire.try_decode(msg_bytes)
                if msg is None:
                    self.damage.undecodable += 1
                    continue
                if msg.type != wire.MsgType.DOT_FRAME:
                    continue
                found = True
                f = msg.payload
                yield frame_dots(f, f.exposure_start_ns * 1e-9, bytes(msg_bytes))
        self.damage.crc_errors = int(d.crc_errors)
        self.damage.skipped_bytes = int(d.skipped_bytes)
        self.damage.truncated_bytes = int(d.buffered)
        if not found:
            extra = f" ({self.damage.describe()})" if self.damage else ""
            raise SessionError(
                f"{self.path} holds no dot frames{extra}: is it a dot log from "
                "`patterntrack record`?"
            )


def _lock_label(j: dict) -> wire.LockLabel:
    """The wire lock label of a jsonl dot frame's `lock` object (rows as `first_row`,
    `last_row` there)."""
    bands = [
        {"first_row_px": b["first_row"], "last_row_px": b["last_row"], "emitter": b["emitter"],
         "emission_index": b["emission_index"], "several": b["several"]}
        for b in j.get("bands", [])
    ]  # fmt: skip
    fields = {k: v for k, v in j.items() if k != "bands"}
    return wire.from_dict("dot_frame", {"lock": {**fields, "bands": bands}}).lock


def _wire_frame(j: dict) -> wire.DotFrame:
    """The wire dot frame of one line of patterntrackd's jsonl output: all dots, and
    its lock label when it has one."""
    dots = j["dots"]
    n = len(dots)
    px = np.asarray([[d["u"], d["v"]] for d in dots], float).reshape(n, 2)
    pts = np.asarray([d["point"] if d.get("point") is not None else [0, 0, 0] for d in dots], float)
    return wire.make_dot_frame(
        int(j["module_id"]), int(j["sequence"]), px, pts.reshape(n, 3),
        intensity=np.asarray([d.get("intensity", 0.0) for d in dots], float),
        area=np.asarray([d.get("area", 0) for d in dots], np.int64),
        quality=np.asarray([d.get("quality", 0) for d in dots], np.int64),
        slot=int(j["slot"]), exposure_start_ns=int(j["exposure_start_ns"]),
        row_time_ns=int(j.get("row_time_ns", 0)), exposure_us=int(j.get("exposure_us", 0)),
        flags=int(j["flags"]), width_px=int(j.get("width", 0)), height_px=int(j.get("height", 0)),
        lock=_lock_label(j["lock"]) if j.get("lock") is not None else None,
    )  # fmt: skip


def frame_files(folder: Path) -> list[Path]:
    """A capture folder's frame images in the order the daemon reads them (by index)."""
    return sorted(p for p in (folder / "frames").glob("*.png") if not p.name.endswith(".depth.png"))


class CaptureRun:
    """A capture folder's frames through the real firmware pipeline (detector, lifter)."""

    def __init__(
        self,
        folder: Path,
        daemon: Path | None = None,
        module_id: int = 0xCAB7,
        log=None,
        free_running: bool = False,
    ):
        if not folder.is_dir():
            raise SessionError(f"{folder} is not a folder")
        if not (folder / "camera.json").is_file() or not (folder / "frames").is_dir():
            raise SessionError(
                f"{folder} is not a capture folder (needs camera.json and frames/); "
                "make one with `patterntrack simulate`"
            )
        self.frames_expected = len(frame_files(folder))
        if self.frames_expected == 0:
            raise SessionError(f"{folder}/frames holds no frames (NNNNNN.png)")
        self.folder = folder
        self.daemon = daemon or find_native_daemon()
        self.module_id = module_id
        self.free_running = free_running  # run the daemon's passive lock: frames labelled
        self.log = log or sys.stderr
        self.damage = Damage()
        self.warnings = 0

    def _relay_stderr(self, stream, last: list[str]) -> None:
        """Pass the daemon's warnings and errors on as they come (bad frames, ...);
        its info lines (source, link, totals) stay quiet."""
        for line in stream:
            line = line.rstrip("\n")
            if not line:
                continue
            last[:] = [line]
            if ": warning:" in line or ": error:" in line:
                self.warnings += 1
                name = "" if line.startswith("patterntrackd:") else "patterntrackd: "
                self.log.write(f"{name}{line}\n")
                self.log.flush()

    def __iter__(self) -> Iterator[Dots]:
        with tempfile.TemporaryDirectory() as tmp:
            cfg = Path(tmp) / "daemon.json"
            settings: dict = {"module_id": self.module_id, "file": {"fps": 0}}
            if self.free_running:
                settings["lock"] = {"emitters": "free-running"}
            cfg.write_text(json.dumps(settings))
            cmd = [str(self.daemon), "--source", f"file:{self.folder}", "--link", "jsonl:-",
                   "--config", str(cfg)]  # fmt: skip
            try:
                proc = subprocess.Popen(
                    cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
                )
            except OSError as e:
                raise SessionError(f"cannot run {self.daemon}: {e.strerror}") from None
            lines: queue.Queue = queue.Queue()  # unbounded: the daemon never waits on us

            def read_stdout() -> None:
                assert proc.stdout is not None
                for line in proc.stdout:
                    lines.put(line)
                lines.put(None)

            last: list[str] = []
            readers = [
                threading.Thread(target=read_stdout, daemon=True),
                threading.Thread(target=self._relay_stderr, args=(proc.stderr, last), daemon=True),
            ]
            for t in readers:
                t.start()
            got = 0
            finished = False
            try:
                while (line := lines.get()) is not None:
                    try:
                        j = json.loads(line)
                    except ValueError:
                        continue
                    if not isinstance(j, dict) or j.get("type") != "dot_frame":
                        continue
                    f = _wire_frame(j)
                    got += 1
                    yield frame_dots(f, f.exposure_start_ns * 1e-9, wire.encode(f.module_id, f))
                finished = True
            finally:
                if not finished and proc.poll() is None:
                    proc.terminate()  # the consumer stopped early (e.g. record --frames)
                rc = proc.wait()
                for t in readers:
                    t.join(5)
            self.damage.bad_frames = max(0, self.frames_expected - got)
            if rc != 0:
                why = last[0] if last else f"exit status {rc}"
                raise SessionError(f"patterntrackd could not replay {self.folder}: {why}")
