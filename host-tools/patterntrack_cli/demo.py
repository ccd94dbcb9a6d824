"""`patterntrack demo`: the end-to-end path on the built-in simulator.

A table scene with N hand-held phones (default 2), each with its clip-on module.
Every module is the real firmware binary (patterntrackd) reading its simulated
capture stream (the IR frames its camera would take, with its phone's depth map
and plane for lifting) and sending dot frames over a real UDP socket on loopback.
The host decodes them (wire protocol), keeps each module's clock in sync (time
sync exchanges), tracks every peer each module sees and compares with the
simulator's truth.

Phases:
1. Slot schedule (patterntrack.slots). The phones cold-start in random slots of a
   superframe of N slots (30 superframes per second). Each superframe every module
   looks in every occupied slot; the simulator renders what its camera sees there
   (both patterns when two phones share the slot); the firmware finds the dots and
   the host's collision detector classifies each capture. Colliding phones back off
   at random; the host sends every new schedule in the authenticated slot-schedule
   message. Repeats until one superframe is clean.
2. Tracking. With the clean schedule each module captures every peer's slot for
   --seconds of scene time, paced in real time; a live terminal view shows
   progress, per-peer pose and error, frame rate and latency (module exposure
   timestamp to pose available on the host, converted with time sync).
3. Summary on the terminal and a plot (out/demo/demo.png): estimated against true
   trajectories and the error over time.

`--bench` runs the modules unpaced, looping over the same frames for BENCH_STEADY_S
seconds once all of them stream, and reports the pipeline's sustained rate per peer,
the CPU per frame and the latency distribution.
"""

from __future__ import annotations

import json
import math
import os
import queue
import secrets
import shutil
import socket
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .cli import CommandError
from .progress import map_with_progress, worker_step

SURFACE = "wood-table"
SUPERFRAME_HZ = 30.0  # each peer is seen this often
MAX_DEVICES = 8
MAX_SCHEDULE_SUPERFRAMES = 40
# Scene time tracked by default, s: two phones 6 s (360 frames to render); more phones
# 3 s, as eight phones make 1680 dot frames per second of scene (about 90 s of
# rendering per second of scene on two cores).
DEFAULT_SECONDS_TWO = 6.0
DEFAULT_SECONDS_MORE = 3.0
DEVICE_ID_BASE = 0x5054_0000_0000_0100  # module ids of the demo's devices
BENCH_MODULE_NICE = 10  # --bench: modules run below the host's priority
NAN3 = np.full(3, np.nan)  # a missing position (shared, never written)
NAN33 = np.full((3, 3), np.nan)  # a missing rotation
# Paced modules: seconds of frames their camera queue holds (32 buffers at 210 FPS,
# 9 MB of raw 640 x 360 frames on the Pi). It rides out the start-up burst, when eight
# modules and the host's first searches share this machine's two cores.
CAMERA_QUEUE_S = 0.15
HOST_RCVBUF_BYTES = 8 << 20  # the host's UDP receive buffer asked for
DATAGRAM_BYTES = 2304  # kernel memory a ~1 KB dot-frame datagram takes in that buffer
HOST_BACKLOG_S = 0.5  # s the host's receive thread may be held up without losing frames
RECEIVE_WAKE_S = 0.1  # the receive thread checks this often whether to stop
STREAM_START_S = 0.3  # paced: the streams start this long after the last module is up
BENCH_STEADY_S = 3.0  # --bench: seconds measured once every module streams
DECODE_ALLOWANCE_S = 0.03  # CPU s per frame allowed for a module's decode-ahead


def device_name(i: int) -> str:
    return "phone-" + "ABCDEFGH"[i]


def module_id(i: int) -> int:
    return DEVICE_ID_BASE + i


# ---------------------------------------------------------------------------
# Scene: phones around a table


def viewer_pose(i: int, n: int, t: float, seed: int):
    """T_world_viewer of phone i's module IR camera at time t (s).

    World: the table top is z = 0 (x east, y north, z up), its centre the origin.
    Phone i is hand-held on its side of the table, 0.7-0.95 m out and 0.65-0.85 m
    up, aimed near the table centre, swaying slowly (each phone its own phases)."""
    from patterntrack.sim.geometry import look_at

    rng = np.random.default_rng([seed & 0xFFFFFFFF, 31, i])
    ph = rng.uniform(0, 2 * math.pi, 6)
    fr = rng.uniform(0.07, 0.16, 6)  # Hz
    az = 2 * math.pi * i / n - math.pi / 2 + 0.22 * math.sin(2 * math.pi * fr[0] * t + ph[0])
    rho = 0.82 + 0.12 * math.sin(2 * math.pi * fr[1] * t + ph[1])
    h = 0.75 + 0.10 * math.sin(2 * math.pi * fr[2] * t + ph[2])
    eye = np.array([rho * math.cos(az), rho * math.sin(az), h])
    aim = np.array(
        [
            0.12 * math.sin(2 * math.pi * fr[3] * t + ph[3]),
            0.08 * math.sin(2 * math.pi * fr[4] * t + ph[4]),
            0.0,
        ]
    )
    roll = 0.3 * math.sin(2 * math.pi * fr[5] * t + ph[5])
    return look_at(eye, aim, up=(0.0, 0.0, 1.0), roll=roll)


def projector_pose(i: int, n: int, t: float, seed: int):
    """T_world_projector of phone i's LiDAR: rigidly beside its module's camera."""
    from patterntrack.sim.scenes import own_projector_extrinsic

    return viewer_pose(i, n, t, seed) @ own_projector_extrinsic()


@dataclass(frozen=True)
class CaptureSpec:
    """One exposure of one module: when, in which slot, who emitted in it."""

    module: int  # device index of the capturing module
    time_s: float  # scene time of the slot's start
    superframe: int
    slot: int
    emitters: tuple  # device indices emitting in that slot


class SlotScene:
    """A sim.scenes-compatible scene: one module's captures, in order, each with
    the patterns of the phones emitting in its slot (its own phone's included when
    it shares the slot: that is a collision it can see)."""

    def __init__(self, module: int, n: int, captures: list[CaptureSpec], seed: int):
        from patterntrack.sim import study

        self.name = f"demo-table:{device_name(module)}"
        self.surface_name = SURFACE
        self.module, self.n, self.captures, self.seed = module, n, captures, seed
        self.surface = study.surface_geometry(SURFACE)

    def frames(self, n_frames: int, seed: int, opts, sensor):
        from patterntrack.sim.scenes import Projector, SceneFrame

        H = opts.camera().height
        full_lo = (H - 1) * sensor.row_time_s
        full_hi = sensor.exposure_s - opts.emitter.pulse_s
        pulse = 0.5 * (full_lo + full_hi)  # the pulse lands inside every row's exposure
        for k, c in enumerate(self.captures[:n_frames]):
            projs = []
            others = [e for e in c.emitters if e != self.module]
            for j, e in enumerate(others):
                role = "peer" if j == 0 and self.module not in c.emitters else "collision"
                T = projector_pose(e, self.n, c.time_s, self.seed)
                projs.append(Projector(device_name(e), role, T, c.slot, pulse))
            if self.module in c.emitters:
                T = projector_pose(self.module, self.n, c.time_s, self.seed)
                projs.append(Projector("own", "own", T, c.slot, pulse))
            T_wv = viewer_pose(self.module, self.n, c.time_s, self.seed)
            yield SceneFrame(k, c.time_s, T_wv, self.surface, tuple(projs))


def render_stream(job: dict) -> int:
    """Worker: render one module's captures into a capture folder; returns frames."""
    from patterntrack.capture import CaptureWriter
    from patterntrack.sim import scenes

    caps = [CaptureSpec(**c) for c in job["captures"]]
    scene = SlotScene(job["module"], job["n"], caps, job["seed"])
    opts = scenes.SceneOptions()
    writer = CaptureWriter(job["folder"], opts.camera(), overwrite=True)
    for fr in scenes.simulate(scene, len(caps), job["seed"], opts):
        writer.write(fr.index, fr.image, fr.depth_mm, fr.plane, fr.meta)
        worker_step()
    return len(caps)


def render_all(jobs: list[dict], workers: int, label: str | None = None) -> None:
    """Renders the jobs' capture folders over `workers` processes, the longest first;
    with a label, a bar of the frames rendered (on stdout, with the demo's output)."""
    jobs = sorted(jobs, key=lambda j: -len(j["captures"]))
    total = sum(len(j["captures"]) for j in jobs)
    map_with_progress(render_stream, jobs, workers, total, label, stream=sys.stdout)


def superframe_captures(schedule, superframe: int, n: int, own_slot_too: bool) -> dict:
    """Captures of every module in one superframe: {module: [CaptureSpec]}.

    own_slot_too: also look in the module's own slot (the collision check)."""
    dev_of = {module_id(i): i for i in range(n)}
    out = {i: [] for i in range(n)}
    slot_s = 1.0 / SUPERFRAME_HZ / schedule.n_slots
    for slot in range(schedule.n_slots):
        emitters = tuple(dev_of[d] for d in schedule.emitters(slot))
        if not emitters:
            continue  # nobody emits: nothing to capture (the slot is empty)
        t = superframe / SUPERFRAME_HZ + slot * slot_s
        for m in range(n):
            if m in emitters and not own_slot_too:
                continue
            out[m].append(CaptureSpec(m, t, superframe, slot, emitters))
    return out


# ---------------------------------------------------------------------------
# Host side: UDP, wire decode, time sync, tracking


@dataclass
class PairTrack:
    """What module `viewer` knows about peer `peer`."""

    viewer: int
    peer: int
    tracker: object
    times: list = field(default_factory=list)  # scene time of each frame
    est: list = field(default_factory=list)  # (3,) estimated projector position, nan if none
    true: list = field(default_factory=list)  # (3,) true projector position, nan if none
    est_R: list = field(default_factory=list)  # (3, 3) estimated projector rotation, nan if none
    true_R: list = field(default_factory=list)  # (3, 3) true projector rotation, nan if none
    # Per frame, like arrivals; latency_s and link_s are nan before the module's clock sync.
    latency_s: list = field(default_factory=list)  # exposure timestamp to pose on the host
    host_s: list = field(default_factory=list)  # decode-to-pose time on the host
    link_s: list = field(default_factory=list)  # exposure timestamp to datagram received
    arrivals: list = field(default_factory=list)  # host monotonic s of each frame
    last: object = None
    lap: int = 0  # --bench: the pass over the frames being tracked

    def errors(self, last: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(position error m, angular error rad) of every frame, or of the `last` few;
        nan where there was no estimate or no truth. Computed when asked, not per frame."""
        k = -last if last else 0
        if not self.est[k:]:
            return np.zeros(0), np.zeros(0)
        pos = np.linalg.norm(np.array(self.est[k:]) - np.array(self.true[k:]), axis=1)
        # angle of R_est^T R_true: trace = sum of the elementwise product
        c = (np.einsum("kij,kij->k", np.array(self.est_R[k:]), np.array(self.true_R[k:])) - 1) / 2
        return pos, np.arccos(np.clip(c, -1.0, 1.0))


class Host:
    """The host's end of the modules' UDP links: decodes their messages (wire
    protocol), runs the time sync exchanges and sends authenticated slot schedules."""

    def __init__(self, n: int, keys: dict[int, bytes]):
        from patterntrack import wire
        from patterntrack.links import udp

        self.wire = wire
        self.udp = udp
        self.n = n
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.receive_buffer = udp.grow_receive_buffer(self.sock, HOST_RCVBUF_BYTES)  # bytes
        # The kernel counts the datagrams this socket dropped when its buffer was full;
        # the next datagram received carries the count.
        udp.count_socket_drops(self.sock)
        self.socket_drops = 0
        self.port = self.sock.getsockname()[1]
        # A thread of its own empties the socket as datagrams arrive and stamps their
        # arrival: while the host tracks (the tracker releases the GIL), the kernel's
        # buffer does not fill, and time sync answers are stamped when they came.
        self.received: queue.SimpleQueue = queue.SimpleQueue()  # (bytes, addr, rx ns)
        self.receiving = True
        self.receiver = threading.Thread(target=self._receive, name="udp-receive", daemon=True)
        self.receiver.start()
        self.addr: dict[int, tuple] = {}  # module id -> its UDP address
        self.sync: dict[int, object] = {}  # module id -> wire.ClockSync
        # Counters start above the wall clock in microseconds (PROTOCOL.md).
        start = time.time_ns() // 1000
        self.signers = {mid: wire.AuthSigner(key, start) for mid, key in keys.items()}
        self.requests: dict[int, int] = {}  # request id -> t1
        self.next_request = 1
        self.acks: dict[int, list] = {}
        self.decode_errors = 0

    def close(self) -> None:
        self.receiving = False
        self.receiver.join()
        self.sock.close()

    def _receive(self) -> None:
        self.sock.settimeout(RECEIVE_WAKE_S)
        while self.receiving:
            try:
                data, addr, drops = self.udp.receive_counting_drops(self.sock, 65536)
            except socket.timeout:
                continue
            except OSError:  # the socket was closed under the thread
                return
            t_rx = time.monotonic_ns()
            if drops is not None:
                self.socket_drops = drops
            self.received.put((data, addr, t_rx))

    def forget_modules(self) -> None:
        """New module processes will send from new ports."""
        self.addr.clear()

    def send(self, mid: int, data: bytes) -> None:
        if mid in self.addr:
            self.sock.sendto(data, self.addr[mid])

    def request_time_sync(self) -> None:
        for mid in self.addr:
            rid = self.next_request
            self.next_request += 1
            t1 = time.monotonic_ns()
            self.requests[rid] = t1
            self.send(mid, self.wire.encode(mid, self.wire.TimeSyncRequest(rid, t1)))

    def synced(self, mid: int) -> bool:
        s = self.sync.get(mid)
        return s is not None and s.estimate.valid

    def to_host_ns(self, mid: int, module_ns: int) -> int:
        return self.sync[mid].module_to_host(module_ns)[0]

    def send_schedule(self, schedule, superframe_start_host_ns: int, only=None) -> None:
        """The slot-schedule message to every module (authenticated), its times
        converted to the module's clock. capture_slot names the first peer's slot;
        slot_owner tells the module every other slot it captures in."""
        owners = [0] * schedule.n_slots
        for dev, slot in schedule.assignment.items():
            owners[slot] = dev
        for mid in list(only if only is not None else self.addr):
            msg = self.wire.SlotSchedule()
            msg.slot_owner = owners
            msg.slot_duration_ns = round(schedule.slot_s * 1e9)
            peers = [s for s in range(schedule.n_slots) if owners[s] not in (0, mid)]
            msg.capture_slot = peers[0] if peers else 0
            start = superframe_start_host_ns
            if self.synced(mid):
                start = self.sync[mid].host_to_module(superframe_start_host_ns)[0]
            msg.superframe_start_ns = int(start)
            self.send(mid, self.signers[mid].encode(mid, msg))

    def poll(self, timeout_s: float):
        """Yield (module id, dot frame, host receive ns) for the dot frames that
        arrive within timeout_s, then for those already received by then; time sync
        answers and acks are handled here."""
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            try:
                yield from self._handle(*self.received.get(timeout=left))
            except queue.Empty:
                break
        for _ in range(self.received.qsize()):
            yield from self._handle(*self.received.get_nowait())

    def _handle(self, data: bytes, addr, t_rx: int):
        """Decodes one datagram; yields (module id, dot frame, receive ns) for a dot frame."""
        MT = self.wire.MsgType
        _, msg = self.wire.try_decode(data)
        if msg is None:
            self.decode_errors += 1
            return
        mid = msg.module_id
        self.addr[mid] = addr
        if msg.type == MT.DOT_FRAME:
            yield mid, msg.payload, t_rx
        elif msg.type == MT.TIME_SYNC_RESPONSE:
            r = msg.payload
            if self.requests.pop(r.request_id, None) == r.t1_host_ns:
                sync = self.sync.setdefault(mid, self.wire.ClockSync())
                sync.add(r.t1_host_ns, r.t2_module_ns, r.t3_module_ns, t_rx)
        elif msg.type == MT.ACK:
            self.acks.setdefault(mid, []).append(msg.payload)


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


def lifted_points(frame) -> np.ndarray:
    """The lifted 3D points (M, 3) of a decoded dot frame, metres, module camera frame."""
    pts = np.asarray(frame.points, dtype=np.float64).reshape(-1, 3)
    return pts[(np.asarray(frame.quality).reshape(-1) & 1).astype(bool)]


def dots_of(frame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(pixels (N, 2), intensity (N,), lifted points (M, 3)) of a decoded dot frame."""
    uv = np.asarray(frame.pixels, dtype=np.float64).reshape(-1, 2)
    inten = np.asarray(frame.intensity, dtype=np.float64).reshape(-1)
    return uv, inten, lifted_points(frame)


# ---------------------------------------------------------------------------
# Terminal view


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


# ---------------------------------------------------------------------------
# The run


@dataclass
class Module:
    index: int
    folder: Path
    proc: object = None
    captures: list = field(default_factory=list)


class Demo:
    def __init__(self, args, firmware: Path, work: Path):
        self.args = args
        self.n = args.devices
        self.seed = args.seed
        self.firmware = firmware
        self.work = work
        self.keys = {module_id(i): secrets.token_bytes(32) for i in range(self.n)}
        self.host = Host(self.n, self.keys)
        self.out = Path(args.out)
        self.greeted: set[int] = set()
        self.logs: dict[int, Path] = {}
        self.nice = -10 if getattr(args, "priority", False) else 0
        self.schedules_sent = 0

    def module_config(
        self, i: int, folder: Path, fps: float, start_with_schedule: bool = False
    ) -> Path:
        from . import modules

        key_file = self.work / f"{device_name(i)}.key"
        key_file.write_text(self.keys[module_id(i)].hex())
        return modules.write_config(
            self.work / f"{device_name(i)}-{folder.name}.json",
            module_id=module_id(i),
            key_file=str(key_file),
            counter_file=str(self.work / f"{device_name(i)}.counter"),
            # sim: a camera stream at fps (0: as fast as the module takes frames)
            sim={"dir": str(folder), "fps": fps, "start_with_schedule": start_with_schedule},
            # The camera's frame queue: CAMERA_QUEUE_S of frames at this rate (a module
            # further behind loses frames), within what the firmware allows.
            camera={"buffers": min(32, max(4, math.ceil(fps * CAMERA_QUEUE_S)))},
            file={"fps": fps, "loop": False},
            status_period_ms=1000,
        )

    def check_modules(self, procs: dict) -> None:
        """A module that exited with an error stops the demo with its log's last line."""
        for i, p in procs.items():
            if p.poll() not in (None, 0):
                log = self.logs.get(i)
                tail = log.read_text(errors="replace").strip().splitlines()[-1:] if log else []
                raise CommandError(
                    f"{device_name(i)}'s module (patterntrackd) exited with status "
                    f"{p.returncode}: {' '.join(tail) or 'no log'}"
                )

    def start_modules(
        self,
        streams: dict[int, Path],
        fps: dict[int, float],
        live: bool,
        niceness: int = 0,
        once: bool = True,
        start_together: bool = False,
    ):
        """niceness > 0 runs the modules at that lower priority (`nice`); once=False
        loops a sim source over its frames until the module is stopped;
        start_together: paced sim sources wait for the slot schedule (see greet)."""
        from . import modules

        procs = {}
        for i, folder in streams.items():
            cfg = self.module_config(i, folder, fps[i], start_with_schedule=start_together)
            source = f"sim:{folder}" if live else f"file:{folder}"
            argv = ["nice", "-n", str(niceness)] if niceness > 0 else []
            argv += [
                str(self.firmware),
                "--source",
                source,
                "--link",
                f"udp://127.0.0.1:{self.host.port}",
                "--config",
                str(cfg),
            ] + (["--once"] if once else [])
            self.logs[i] = self.work / f"{device_name(i)}-{folder.name}.log"
            procs[i] = modules.spawn(argv, self.logs[i])
        return procs

    def greet(self, schedule, together: int = 0) -> None:
        """Modules heard from for the first time get a time sync request and the
        current schedule (slot-schedule message, signed with their pairing key).
        together > 0: the schedule waits until that many modules are heard, then goes
        to all of them with one superframe start STREAM_START_S ahead; modules whose
        sources start with the schedule then stream together, as the cameras of a rig
        powered up at once would."""
        new = [mid for mid in self.host.addr if mid not in self.greeted]
        if not new:
            return
        self.greeted.update(new)
        self.host.request_time_sync()
        if not together:
            self.host.send_schedule(schedule, time.monotonic_ns(), only=new)
            self.schedules_sent += len(new)
        elif len(self.greeted) >= together:  # the last module just appeared
            start = time.monotonic_ns() + round(STREAM_START_S * 1e9)
            self.host.send_schedule(schedule, start)
            self.schedules_sent += len(self.greeted)

    def schedules_acked(self) -> int:
        """Slot-schedule messages the modules acknowledged as applied."""
        w = self.host.wire
        return sum(
            a.acked_type == w.MsgType.SLOT_SCHEDULE and a.code == w.Error.OK
            for acks in self.host.acks.values()
            for a in acks
        )

    # -- phase 1 ----------------------------------------------------------
    def schedule_phase(self) -> dict:
        from patterntrack.slots import CollisionDetector, SlotScheduler

        from . import modules

        sched = SlotScheduler(self.n, 1.0 / SUPERFRAME_HZ / self.n, seed=self.seed)
        for i in range(self.n):
            sched.join(module_id(i))  # cold start: each phone picks a slot at random
        det = CollisionDetector()
        history = []
        sf = 0
        while sf < MAX_SCHEDULE_SUPERFRAMES:
            s = sched.schedule
            caps = superframe_captures(s, sf, self.n, own_slot_too=True)
            streams, jobs = {}, []
            for m, cl in caps.items():
                if not cl:
                    continue
                folder = self.work / f"sched-{sf:02d}-{device_name(m)}"
                streams[m] = folder
                jobs.append(
                    {
                        "module": m,
                        "n": self.n,
                        "seed": self.seed,
                        "folder": str(folder),
                        "captures": [c.__dict__ for c in cl],
                    }
                )
            render_all(jobs, self.args.jobs)
            procs = self.start_modules(streams, {m: 0.0 for m in streams}, live=False)
            got = {m: [] for m in streams}
            deadline = time.monotonic() + 30
            self.host.forget_modules()
            self.greeted.clear()
            while any(p.poll() is None for p in procs.values()) and time.monotonic() < deadline:
                for mid, fr, _ in self.host.poll(0.05):
                    got[mid - DEVICE_ID_BASE].append(fr)
                self.greet(s)
            for mid, fr, _ in self.host.poll(0.1):
                got[mid - DEVICE_ID_BASE].append(fr)
            self.check_modules(procs)
            for p in procs.values():
                modules.stop(p)
            collided = 0
            for m, frames in got.items():
                for fr in frames:
                    if fr.sequence >= len(caps[m]):
                        continue
                    c = caps[m][fr.sequence]
                    uv, inten, _ = dots_of(fr)
                    obs = det.classify(uv, inten)
                    sched.report(c.slot, obs)
                    collided += obs.verdict.value == "collision"
            truly_clean = s.is_collision_free()
            verdicts = sched.slot_verdicts()
            sched.end_superframe()
            history.append(
                {
                    "superframe": sf,
                    "assignment": {
                        device_name(d - DEVICE_ID_BASE): v for d, v in s.assignment.items()
                    },
                    "verdicts": {k: v.value for k, v in verdicts.items()},
                    "captures_flagged": collided,
                    "truly_collision_free": truly_clean,
                }
            )
            line = (
                f"  superframe {sf:2d}: slots "
                + " ".join(
                    f"{device_name(d - DEVICE_ID_BASE)[-1]}{v}"
                    for d, v in sorted(s.assignment.items())
                )
                + f"  -> {sum(v.value == 'collision' for v in verdicts.values())} slot(s) "
                f"collided, {collided} capture(s) flagged"
            )
            print(line, flush=True)
            sf += 1
            if sched.converged:
                break
        for d in list(self.work.glob("sched-*")):
            shutil.rmtree(d, ignore_errors=True)
        return {
            "scheduler": sched,
            "history": history,
            "superframes": sf,
            "clean_after": sched.clean_since,
        }

    # -- phase 2 ----------------------------------------------------------
    def track_phase(self, schedule, bench: bool) -> dict:
        import patterntrack as pt
        from patterntrack.capture import Capture, truth_peers

        from . import modules

        n_sf = int(round(self.args.seconds * SUPERFRAME_HZ))
        t_off = 2.0  # scene time after the schedule phase
        caps = {m: [] for m in range(self.n)}
        for k in range(n_sf):
            sf_caps = superframe_captures(schedule, k, self.n, own_slot_too=False)
            for m, cl in sf_caps.items():
                caps[m].extend(
                    CaptureSpec(c.module, c.time_s + t_off, k, c.slot, c.emitters) for c in cl
                )
        jobs, streams = [], {}
        for m, cl in caps.items():
            folder = self.work / f"track-{device_name(m)}"
            streams[m] = folder
            jobs.append(
                {
                    "module": m,
                    "n": self.n,
                    "seed": self.seed,
                    "folder": str(folder),
                    "captures": [c.__dict__ for c in cl],
                }
            )
        total = sum(len(c) for c in caps.values())
        render_all(
            jobs,
            self.args.jobs,
            label=f"rendering IR frames ({self.n} modules, {self.args.seconds:g} s)",
        )
        # Truth per module frame, from each frame's metadata alone (no image decoding).
        truth = {}
        for m, folder in streams.items():
            truth[m] = []
            for i in Capture(folder).indices:
                meta = json.loads((folder / "frames" / f"{i:06d}.json").read_text())
                peers = [p for p in truth_peers(meta) if p.role == "peer"]
                truth[m].append(peers[0] if peers else None)
        model = pt.PatternModel.builtin("iphone-lidar")
        pairs = {
            (m, p): PairTrack(m, p, pt.Tracker(model))
            for m in range(self.n)
            for p in range(self.n)
            if m != p
        }
        rate = {m: SUPERFRAME_HZ * len(schedule.capture_slots(module_id(m))) for m in range(self.n)}
        fps = {m: 0.0 if bench else rate[m] for m in range(self.n)}
        view = View()
        self.host.forget_modules()
        self.greeted.clear()
        if self.nice:  # after rendering: the host and the modules it starts (inherited)
            os.setpriority(os.PRIO_PROCESS, 0, os.getpriority(os.PRIO_PROCESS, 0) + self.nice)
        # Unpaced (bench), 8 busy module processes would take the host's fair share
        # of the CPU and frames would queue in its socket for seconds; on hardware
        # every module has its own CPU. The modules yield to the host instead.
        # Under --bench the modules loop over their frames (no --once): each decodes its
        # folder first, so they start streaming at different times, and the rate is
        # measured once all of them stream.
        # Paced, each module waits (after decoding its folder) for the schedule, which
        # goes out once all of them are up: their streams start together.
        drops_before = self.host.socket_drops
        procs = self.start_modules(
            streams,
            fps,
            live=True,
            niceness=BENCH_MODULE_NICE if bench else 0,
            once=not bench,
            start_together=not bench,
        )
        scene_s = n_sf / SUPERFRAME_HZ  # one pass over the rendered frames
        # Per module, every frame taken: (host monotonic s of arrival, sequence).
        sequences: dict[int, list] = {m: [] for m in range(self.n)}
        start = time.monotonic()
        received = 0
        last_sync = 0.0
        last_draw = 0.0
        # Each module decodes its capture folder before its first frame (about 10 ms of
        # CPU per frame here, all modules sharing the cores): allow for that too.
        decode_s = DECODE_ALLOWANCE_S * total / max(1, os.cpu_count() or 1)
        timeout = 30 + 3 * self.args.seconds + decode_s
        drained = False
        cpu = CpuMeter(procs)
        try:
            while time.monotonic() - start < timeout:
                cpu.sample()
                alive = any(p.poll() is None for p in procs.values())
                self.check_modules(procs)
                now = time.monotonic()
                if now - last_sync > (0.2 if now - start < 1 else 1.0):
                    self.host.request_time_sync()
                    last_sync = now
                self.greet(schedule, together=0 if bench else self.n)
                # Bench: the measured window opens when the last module starts streaming.
                steady_since = (
                    max(q[0][0] for q in sequences.values())
                    if bench and all(sequences.values())
                    else None
                )
                if steady_since is not None and now - steady_since >= BENCH_STEADY_S:
                    break
                for mid, fr, t_rx in self.host.poll(0.02):
                    m = mid - DEVICE_ID_BASE
                    if not 0 <= m < self.n:
                        continue
                    # Looping (bench): pass `lap` over the frames, scene time runs on.
                    lap, seq = divmod(fr.sequence, len(caps[m]))
                    if lap and not bench:
                        continue
                    sequences[m].append((t_rx * 1e-9, fr.sequence))
                    c = caps[m][seq]
                    t_scene = c.time_s + lap * scene_s
                    peer = c.emitters[0]
                    pr = pairs[(m, peer)]
                    if lap != pr.lap:  # the scene starts over: a new session, not a jump
                        pr.tracker.reset()
                        pr.lap = lap
                    pts = lifted_points(fr)
                    est = pr.tracker.update(pts, t_scene) if len(pts) else None
                    t_pose = time.monotonic_ns()
                    pr.host_s.append((t_pose - t_rx) * 1e-9)
                    received += 1
                    cpu.on_frame(m, received)
                    tr = truth[m][seq]
                    pr.times.append(t_scene - t_off)
                    pr.arrivals.append(t_rx * 1e-9)
                    if self.host.synced(mid):
                        exp_host = self.host.to_host_ns(mid, fr.exposure_start_ns)
                        pr.latency_s.append((t_pose - exp_host) * 1e-9)
                        pr.link_s.append((t_rx - exp_host) * 1e-9)
                    else:
                        pr.latency_s.append(math.nan)
                        pr.link_s.append(math.nan)
                    ok = est is not None and est.ok and tr is not None
                    pr.true.append(tr.t if tr is not None else NAN3)
                    pr.true_R.append(tr.R if tr is not None else NAN33)
                    pr.est.append(est.t if ok else NAN3)
                    pr.est_R.append(est.R if ok else NAN33)
                    pr.last = est if ok else pr.last
                if now - last_draw > 0.25 or not alive:
                    last_draw = now
                    if not bench:
                        progress = received / max(total, 1)
                    elif steady_since is not None:
                        progress = (now - steady_since) / BENCH_STEADY_S
                    else:
                        progress = 0.0
                    view.draw(self.live_lines(pairs, received, progress, start), force=not alive)
                if not alive and not drained:
                    drained = True  # one more pass to take the last datagrams
                elif not alive:
                    break
        finally:
            for p in procs.values():
                modules.stop(p)
        module_ms, host_ms = cpu.per_frame_ms(received)
        return {
            "pairs": pairs,
            "sequences": sequences,
            "received": received,
            "total": total,
            "elapsed": time.monotonic() - start,
            "rate": rate,
            "module_cpu_ms": module_ms,
            "host_cpu_ms": host_ms,
            "socket_drops": self.host.socket_drops - drops_before,
        }

    def live_lines(self, pairs, received: int, progress: float, start: float) -> list[str]:
        el = time.monotonic() - start
        lines = [
            f"tracking {_bar(progress)}  {received} dot frames  {el:5.1f} s",
            "  module  sees     position in module frame (m)     err cm  err deg   FPS"
            "   latency ms",
        ]
        for (m, p), pr in sorted(pairs.items()):
            if not pr.times:
                lines.append(f"  {device_name(m)} {device_name(p)}   waiting")
                continue
            e = pr.last
            pos = (
                "    (no estimate yet)      "
                if e is None
                else "({:+.3f}, {:+.3f}, {:+.3f})".format(*np.asarray(e.t))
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


# ---------------------------------------------------------------------------
# Summary and plot


def summarize(result: dict, n: int) -> tuple[list[str], dict, dict | None]:
    pairs = result["pairs"]
    lines = ["", "Summary (simulated scene; figures from the simulator, not hardware):"]
    lines.append(
        "  module  sees     frames  6-DOF   pos err cm (mean/median)"
        "  ang err deg (mean/median)  FPS"
    )
    all_pos, all_ang = [], []
    stats = {}
    for (m, p), pr in sorted(pairs.items()):
        pe, ae = pr.errors()
        ok = np.isfinite(pe)
        fps = 0.0
        if len(pr.arrivals) > 1:
            fps = (len(pr.arrivals) - 1) / max(pr.arrivals[-1] - pr.arrivals[0], 1e-9)
        share = ok.mean() if len(ok) else 0.0
        lines.append(
            f"  {device_name(m)} {device_name(p)}  {len(pe):6d}  {100 * share:5.1f} %   "
            f"{_m(pe[ok] * 100)}              {_m(np.degrees(ae[ok]))}              {fps:5.1f}"
        )
        all_pos.extend(pe[ok])
        all_ang.extend(ae[ok])
        stats[f"{device_name(m)}->{device_name(p)}"] = {
            "frames": int(len(pe)),
            "estimated": float(share),
            "pos_cm_mean": float(np.mean(pe[ok]) * 100) if ok.any() else None,
            "ang_deg_mean": float(np.degrees(np.mean(ae[ok]))) if ok.any() else None,
            "fps": fps,
        }

    def per_frame(name: str, window: tuple[float, float] | None = None) -> np.ndarray:
        """One per-frame list of every pair, ms, synced frames only (within window)."""
        out = []
        for pr in pairs.values():
            x = np.array(getattr(pr, name)) * 1e3
            if window is not None:
                t = np.array(pr.arrivals)
                x = x[(t >= window[0]) & (t <= window[1])]
            out.append(x[np.isfinite(x)])
        return np.concatenate(out) if out else np.zeros(0)

    lat, link, host = per_frame("latency_s"), per_frame("link_s"), per_frame("host_s")
    window = streaming_window(result["sequences"])
    steady_lat = per_frame("latency_s", window) if window else np.zeros(0)
    lines.append(
        f"  all peers: position error {_m(np.array(all_pos) * 100)} cm, angular error "
        f"{_m(np.degrees(np.array(all_ang)))} deg"
    )
    if len(lat):
        lines.append(
            "  latency (module exposure timestamp -> pose on host, via time sync): median "
            f"{np.median(lat):.2f} ms, 95th percentile {np.percentile(lat, 95):.2f} ms, "
            f"max {lat.max():.2f} ms over {len(lat)} frames"
        )
    else:
        lines.append(
            "  latency (module exposure timestamp -> pose on host): not measured, no module's "
            "clock was in sync before its frames arrived"
        )
    if len(link):
        lines.append(
            f"    of which module (detect, lift, encode, send) + loopback: median "
            f"{np.median(link):.2f} ms; host (queue, decode, track): median "
            f"{np.median(host):.2f} ms"
        )
    if len(steady_lat) and n > 2:  # with many modules, their start-up overlaps the run
        lines.append(
            f"    once all {n} modules stream ({window[1] - window[0]:.1f} s): median "
            f"{np.median(steady_lat):.2f} ms, 95th percentile "
            f"{np.percentile(steady_lat, 95):.2f} ms over {len(steady_lat)} frames"
        )
    latency = (
        {
            "median": float(np.median(lat)),
            "p95": float(np.percentile(lat, 95)),
            "n": len(lat),
            "module_and_link_median": float(np.median(link)) if len(link) else None,
            "host_median": float(np.median(host)) if len(host) else None,
            "steady_median": float(np.median(steady_lat)) if len(steady_lat) else None,
            "steady_p95": float(np.percentile(steady_lat, 95)) if len(steady_lat) else None,
        }
        if len(lat)
        else None
    )
    return lines, stats, latency


def streaming_window(sequences: dict[int, list]) -> tuple[float, float] | None:
    """Host monotonic s from the last module's first frame to the first module's last
    (sequences: per module, (arrival s, sequence) in arrival order): all modules stream
    (none still decoding its capture folder, none finished yet). None when that span
    is empty."""
    taken = [q for q in sequences.values() if q]
    if not taken:
        return None
    first, last = max(q[0][0] for q in taken), min(q[-1][0] for q in taken)
    return (first, last) if first < last else None


def lost_in(sequences: dict[int, list], window: tuple[float, float]) -> int:
    """Frames the modules lost (gaps in their sequence) between frames that
    arrived within window (host monotonic s)."""
    lost = 0
    for arrivals in sequences.values():
        seq = sorted(q for t, q in arrivals if window[0] <= t <= window[1])
        lost += sum(b - a - 1 for a, b in zip(seq, seq[1:]) if b > a + 1)
    return lost


def bench_figures(result: dict, n: int) -> dict:
    """Throughput of the whole run (modules unpaced) and of the host alone."""
    pairs = result["pairs"].values()
    arrivals = [t for pr in pairs for t in pr.arrivals]
    span = max(arrivals) - min(arrivals) if len(arrivals) > 1 else math.nan
    per_peer = [len(pr.arrivals) / span for pr in pairs] if span > 0 else [0.0]
    w0, w1 = streaming_window(result["sequences"]) or (math.nan, math.nan)
    window = w1 - w0 if w1 > w0 else math.nan
    in_window = sum(w0 <= t <= w1 for t in arrivals)
    peer_in_window = [sum(w0 <= t <= w1 for t in pr.arrivals) / window for pr in pairs]
    host = np.array([x for pr in pairs for x in pr.host_s])
    host_med = float(np.median(host)) if len(host) else math.nan
    host_mean = float(np.mean(host)) if len(host) else math.nan
    needed = SUPERFRAME_HZ * n * (n - 1)
    module_ms = result.get("module_cpu_ms", math.nan)
    host_cpu_ms = result.get("host_cpu_ms", math.nan)
    return {
        "frames": len(arrivals),
        "span_s": span,
        "frames_per_s": len(arrivals) / span if span > 0 else math.nan,
        "slowest_peer_fps": min(per_peer),
        "steady_s": window,
        "steady_frames_per_s": in_window / window if window > 0 else math.nan,
        "steady_slowest_peer_fps": min(peer_in_window) if window > 0 else math.nan,
        "needed_frames_per_s": needed,
        "host_ms_median": host_med * 1e3,
        "host_ms_mean": host_mean * 1e3,
        # Capacity from the mean: the frames that search cost what the median hides.
        "host_capacity_per_s": 1.0 / host_mean if host_mean > 0 else math.nan,
        # CPU time per dot frame (all stages), and the cores real time would take.
        "module_cpu_ms_per_frame": module_ms,
        "host_cpu_ms_per_frame": host_cpu_ms,
        "cores_needed": needed * (module_ms + host_cpu_ms) * 1e-3,
    }


def _m(a: np.ndarray) -> str:
    a = np.asarray(a)
    if len(a) == 0:
        return "   -  /   -  "
    return f"{np.mean(a):6.2f} / {np.median(a):6.2f}"


def plot(result: dict, seed: int, n: int, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pairs = sorted(result["pairs"].items())
    fig, axes = plt.subplots(1, 4, figsize=(20, 5), constrained_layout=True)
    ax_xy, ax_z, ax_e, ax_a = axes
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    worst_ang = 0.0  # radians
    for k, ((m, p), pr) in enumerate(pairs):
        if not pr.times:
            continue
        col = colors[k % len(colors)]
        t = np.array(pr.times)
        est = np.array(pr.est)
        true = np.array(pr.true)
        lab = f"{device_name(m)} sees {device_name(p)}"
        ax_xy.plot(true[:, 0], true[:, 2], "-", color=col, lw=2, alpha=0.4, label=f"{lab}: truth")
        ax_xy.plot(est[:, 0], est[:, 2], ".", color=col, ms=2, label=f"{lab}: estimate")
        ax_z.plot(t, true[:, 1], "-", color=col, lw=2, alpha=0.4)
        ax_z.plot(t, est[:, 1], ".", color=col, ms=2)
        pos_err, ang_err = pr.errors()
        ax_e.plot(t, pos_err * 100, ".", color=col, ms=3, label=lab)
        ax_a.plot(t, np.degrees(ang_err), ".", color=col, ms=3)
        worst_ang = max(worst_ang, float(np.nanmax(ang_err, initial=0.0)))
    ax_xy.set_xlabel("x in the module's camera frame (m)")
    ax_xy.set_ylabel("z (forward) (m)")
    ax_xy.set_title("peer projector position: estimate (dots) vs truth (line)")
    if len(pairs) <= 6:
        ax_xy.legend(fontsize=7)
    ax_z.set_xlabel("time (s)")
    ax_z.set_ylabel("y (down) in the module's camera frame (m)")
    ax_z.set_title("y over time")
    ax_e.set_xlabel("time (s)")
    ax_e.set_ylabel("position error (cm)")
    ax_e.set_title("position error over time")
    ax_a.set_xlabel("time (s)")
    ax_a.set_ylabel("angular error (deg)")
    # Linear while every error is small; symlog keeps a 180-degree twin and 0.05 deg readable.
    if worst_ang > np.radians(5.0):
        ax_a.set_yscale("symlog", linthresh=1.0)
    else:
        ax_a.set_ylim(bottom=0.0)
    ax_a.set_title("angular error over time")
    if len(pairs) <= 6:
        ax_e.legend(fontsize=7)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(f"PatternTrack demo (simulator): {n} phones on a table, seed {seed}")
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ---------------------------------------------------------------------------
# Command


def register(sub) -> None:
    p = sub.add_parser(
        "demo",
        help="run the end-to-end demo on the built-in simulator",
        description=__doc__.split("\n\n")[0],
    )
    p.add_argument("--devices", type=int, default=2, help=f"phones on the table (2..{MAX_DEVICES})")
    p.add_argument(
        "--seconds",
        type=float,
        help=f"scene time to track (default {DEFAULT_SECONDS_TWO:g} s for two phones, "
        f"{DEFAULT_SECONDS_MORE:g} s for more)",
    )
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--out", default="out/demo", help="output folder (default out/demo)")
    p.add_argument("--firmware", help="patterntrackd binary (default: the release build)")
    p.add_argument(
        "--bench", action="store_true", help="run the modules unpaced: throughput and latency"
    )
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="render processes")
    p.add_argument(
        "--priority",
        action="store_true",
        help="run the modules and the host at raised scheduling priority while tracking "
        "(root only): on a shared machine this approximates hardware, where every module "
        "has its own CPU",
    )
    p.set_defaults(func=run)


def run(args) -> int:
    from . import modules

    if not 2 <= args.devices <= MAX_DEVICES:
        raise CommandError(f"--devices must be 2..{MAX_DEVICES}, got {args.devices}")
    if args.seconds is None:
        args.seconds = DEFAULT_SECONDS_TWO if args.devices == 2 else DEFAULT_SECONDS_MORE
    if not 0.5 <= args.seconds <= 120:
        raise CommandError(f"--seconds must be 0.5..120, got {args.seconds}")
    firmware = modules.find_firmware(args.firmware)
    if args.priority and os.geteuid() != 0:
        raise CommandError("--priority needs root (it raises scheduling priority)")
    modules.install_signal_handlers()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix="patterntrack-demo-"))
    demo = None
    t0 = time.monotonic()
    try:
        demo = Demo(args, firmware, work)
        print(
            f"PatternTrack demo: {args.devices} simulated phones on a {SURFACE}, each with a "
            f"module running {firmware.name} (UDP to 127.0.0.1:{demo.host.port})"
        )
        rate = SUPERFRAME_HZ * args.devices * (args.devices - 1)  # dot frames/s, all peers
        held_s = demo.host.receive_buffer / DATAGRAM_BYTES / rate
        if held_s < HOST_BACKLOG_S:
            print(
                f"note: the host's UDP receive buffer ({demo.host.receive_buffer >> 10} KiB, "
                f"net.core.rmem_max) holds about {held_s * 1e3:.0f} ms of dot frames at "
                f"{rate:.0f} frames/s; a receive thread held up longer (a stall of this "
                f"machine) drops frames. `sysctl -w net.core.rmem_max={HOST_RCVBUF_BYTES}` "
                "raises it"
            )
        print(
            f"slot schedule: {args.devices} slots per superframe at {SUPERFRAME_HZ:g} Hz, "
            "cold start"
        )
        sched = demo.schedule_phase()
        s = sched["scheduler"].schedule
        if not sched["scheduler"].converged:
            raise CommandError(
                f"the slot schedule was still colliding after {sched['superframes']} superframes"
            )
        print(
            f"schedule collision-free after {sched['clean_after']} superframe(s) of back-off: "
            + ", ".join(
                f"{device_name(d - DEVICE_ID_BASE)} slot {v}"
                for d, v in sorted(s.assignment.items())
            )
        )
        hist = sched["history"]
        false_alarm = sum(h["truly_collision_free"] and h["captures_flagged"] > 0 for h in hist)
        missed = sum(not h["truly_collision_free"] and h["captures_flagged"] == 0 for h in hist)
        print(
            f"  collision detector against the truth: {missed} colliding superframe(s) missed, "
            f"{false_alarm} clean superframe(s) with a false alarm"
        )
        for i in range(args.devices):
            peers = [device_name(p - DEVICE_ID_BASE) for p in s.peers_seen(module_id(i))]
            print(f"  {device_name(i)}'s module captures {', '.join(peers)}")
        res = demo.track_phase(s, bench=args.bench)
        lines, stats, latency = summarize(res, args.devices)
        print("\n".join(lines))
        # Both phases: the schedule phase's short-lived modules often exit before their
        # ack; the tracking phase's modules get the final schedule when first heard.
        print(
            f"  slot-schedule messages: {demo.schedules_sent} sent (signed), "
            f"{demo.schedules_acked()} acknowledged as applied by the modules"
        )
        missing = [
            f"{device_name(m)}->{device_name(p)}"
            for (m, p), pr in res["pairs"].items()
            if not pr.times
        ]
        seen = "yes" if not missing else "NO, missing " + ", ".join(missing)
        print(f"  each module saw each peer: {seen}")
        bench = None
        real_time = None
        if not args.bench:
            fps = [st["fps"] for st in stats.values()]
            window = streaming_window(res["sequences"])
            real_time = {
                "rendered": res["total"],
                "tracked": res["received"],
                "lost": res["total"] - res["received"],
                "lost_once_all_stream": lost_in(res["sequences"], window) if window else None,
                "dropped_by_host_socket": res["socket_drops"],
                "peer_fps_min": min(fps, default=0.0),
            }
            steady = (
                f", {real_time['lost_once_all_stream']} of them once all {args.devices} stream"
                if window and args.devices > 2
                else ""
            )
            lost = f"{real_time['lost']} lost by modules running behind their camera"
            if res["socket_drops"]:
                lost = (
                    f"{real_time['lost']} lost: {res['socket_drops']} dropped by the host's full "
                    f"receive buffer ({demo.host.receive_buffer >> 10} KiB), "
                    f"{max(0, real_time['lost'] - res['socket_drops'])} by modules running "
                    "behind their camera"
                )
            print(
                f"  real time: {real_time['tracked']} of {real_time['rendered']} dot frames "
                f"tracked ({lost}{steady}), slowest peer {real_time['peer_fps_min']:.1f} of "
                f"{SUPERFRAME_HZ:g} FPS"
            )
        if args.bench:
            bench = bench_figures(res, args.devices)
            print(
                f"  bench: {bench['frames']} dot frames in {bench['span_s']:.2f} s = "
                f"{bench['frames_per_s']:.0f} frames/s through {args.devices} modules and the "
                f"host on this machine; slowest peer {bench['slowest_peer_fps']:.1f} FPS "
                f"(real time needs {SUPERFRAME_HZ:g} per peer, {bench['needed_frames_per_s']:.0f} "
                "frames/s in all)"
            )
            print(
                f"  steady state (all {args.devices} modules streaming, "
                f"{bench['steady_s']:.2f} s): {bench['steady_frames_per_s']:.0f} frames/s, "
                f"slowest peer {bench['steady_slowest_peer_fps']:.1f} FPS"
            )
            print(
                f"  host alone (decode + track, one core): median "
                f"{bench['host_ms_median']:.2f} ms, mean {bench['host_ms_mean']:.2f} ms "
                f"per frame = {bench['host_capacity_per_s']:.0f} frames/s capacity"
            )
            print(
                f"  CPU per dot frame: modules {bench['module_cpu_ms_per_frame']:.2f} ms "
                f"(detect, lift, encode, send), host {bench['host_cpu_ms_per_frame']:.2f} ms "
                f"(receive, decode, track, view): {bench['needed_frames_per_s']:.0f} frames/s "
                f"take {bench['cores_needed']:.2f} cores (this machine has {os.cpu_count()}, "
                f"shared; load average {os.getloadavg()[0]:.1f})"
            )
        png = out / "demo.png"
        plot(res, args.seed, args.devices, png)
        summary = {
            "devices": args.devices,
            "seed": args.seed,
            "seconds": args.seconds,
            "schedule": {
                "superframes_until_clean": sched["clean_after"],
                "history": sched["history"],
                "final": {device_name(d - DEVICE_ID_BASE): v for d, v in s.assignment.items()},
            },
            "pairs": stats,
            "latency_ms": latency,
            "bench": bench,
            "real_time": real_time,
            "source": "simulator",
        }
        (out / "summary.json").write_text(json.dumps(summary, indent=1))
        print(f"wrote {png} and {out / 'summary.json'} ({time.monotonic() - t0:.0f} s in total)")
        return 0
    finally:
        modules.stop_all()
        if demo is not None:
            demo.host.close()
        shutil.rmtree(work, ignore_errors=True)
