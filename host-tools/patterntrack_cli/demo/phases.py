"""The demo's two phases, directing the scene, the module processes and the host.

1. Slot schedule (patterntrack.slots): per superframe, render what every module
   captures, run the modules over it, classify each capture from its dot frames,
   back the colliding phones off and send the new schedule, until a superframe is
   clean.
2. Tracking: with the clean schedule, render --seconds of captures, run the modules
   paced (or unpaced with --bench) and track every peer each module sees, against
   the simulator's truth.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import time
from pathlib import Path

from .host import Host
from .pairs import PairTrack, dots_of, lifted_points
from .processes import ModuleProcesses
from .receive import ReceiveLoop
from .scene import CaptureSpec, device_name, module_id, render_all, superframe_captures
from .settings import (
    BENCH_MODULE_NICE,
    BENCH_STEADY_S,
    DECODE_ALLOWANCE_S,
    DEVICE_ID_BASE,
    MAX_SCHEDULE_SUPERFRAMES,
    STREAM_START_S,
    SUPERFRAME_HZ,
)


class Demo:
    """One run: the host, the module processes and the two phases."""

    def __init__(self, args, firmware: Path, work: Path):
        self.args = args
        self.n = args.devices
        self.seed = args.seed
        self.firmware = firmware
        self.work = work
        self.keys = {module_id(i): secrets.token_bytes(32) for i in range(self.n)}
        self.host = Host(self.n, self.keys)
        self.processes = ModuleProcesses(firmware, work, self.keys, self.host.port)
        self.out = Path(args.out)
        self.greeted: set[int] = set()
        self.nice = -10 if getattr(args, "priority", False) else 0
        self.schedules_sent = 0

    def greet(self, schedule, together: int = 0) -> None:
        """Modules heard from for the first time get a time sync request and the
        current schedule (slot-schedule message, signed with their pairing key).
        together > 0: the schedule waits until that many modules are heard, then goes
        to all of them with one superframe start STREAM_START_S ahead; modules whose
        sources start with the schedule then stream together, as the cameras of a rig
        powered up at once would."""
        new = [mid for mid in self.host.modules.heard if mid not in self.greeted]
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
        from patterntrack import wire

        return sum(
            a.acked_type == wire.MsgType.SLOT_SCHEDULE and a.code == wire.Error.OK
            for _, a in self.host.acks
        )

    # -- phase 1 ----------------------------------------------------------
    def _render_job(self, module: int, folder: Path, captures) -> dict:
        """One module's capture stream for the rendering pool."""
        return {
            "module": module,
            "n": self.n,
            "seed": self.seed,
            "folder": str(folder),
            "captures": [c.__dict__ for c in captures],
        }

    def schedule_phase(self) -> dict:
        from patterntrack.slots import CollisionDetector, SlotScheduler

        from .. import modules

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
                jobs.append(self._render_job(m, folder, cl))
            render_all(jobs, self.args.jobs)
            procs = self.processes.start(streams, {m: 0.0 for m in streams}, live=False)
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
            self.processes.check(procs)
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
            jobs.append(self._render_job(m, folder, cl))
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
        # The simulated emitter shows the model's default phase (sim/scenes.py).
        model = model.select(model.default_phase)
        pairs = {
            (m, p): PairTrack(m, p, pt.Tracker(model))
            for m in range(self.n)
            for p in range(self.n)
            if m != p
        }
        rate = {m: SUPERFRAME_HZ * len(schedule.capture_slots(module_id(m))) for m in range(self.n)}
        fps = {m: 0.0 if bench else rate[m] for m in range(self.n)}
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
        procs = self.processes.start(
            streams,
            fps,
            live=True,
            niceness=BENCH_MODULE_NICE if bench else 0,
            once=not bench,
            start_together=not bench,
        )
        scene_s = n_sf / SUPERFRAME_HZ  # one pass over the rendered frames
        # Each module decodes its capture folder before its first frame (about 10 ms of
        # CPU per frame here, all modules sharing the cores): allow for that too.
        decode_s = DECODE_ALLOWANCE_S * total / max(1, os.cpu_count() or 1)
        loop = ReceiveLoop(self, procs, pairs, 30 + 3 * self.args.seconds + decode_s)

        def steady_since() -> float | None:
            """Bench: the measured window opens when the last module starts streaming."""
            seqs = loop.sequences.values()
            return max(q[0][0] for q in seqs) if bench and all(seqs) else None

        def before_poll(loop, now) -> bool:
            self.greet(schedule, together=0 if bench else self.n)
            since = steady_since()
            return since is None or now - since < BENCH_STEADY_S

        def on_frame(m, mid, fr, t_rx) -> bool:
            # Looping (bench): pass `lap` over the frames, scene time runs on.
            lap, seq = divmod(fr.sequence, len(caps[m]))
            if lap and not bench:
                return False
            c = caps[m][seq]
            pr = pairs[(m, c.emitters[0])]
            if lap != pr.lap:  # the scene starts over: a new session, not a jump
                pr.tracker.reset()
                pr.lap = lap
            pts = lifted_points(fr)
            est = pr.tracker.update(pts, c.time_s + lap * scene_s) if len(pts) else None
            t_pose = time.monotonic_ns()
            tr = truth[m][seq]
            exposure = (
                self.host.to_host_ns(mid, fr.exposure_start_ns) if self.host.synced(mid) else None
            )
            posed = est is not None and est.ok
            pr.record(
                c.time_s + lap * scene_s - t_off,
                t_rx,
                t_pose,
                exposure,
                (tr.R, tr.t) if tr is not None else None,
                (est.R, est.t) if posed else None,
            )
            return True

        def progress(loop, now) -> float:
            if not bench:
                return loop.received / max(total, 1)
            since = steady_since()
            return 0.0 if since is None else (now - since) / BENCH_STEADY_S

        loop.run(on_frame, progress, before_poll)
        return {
            **loop.result(),
            "total": total,
            "rate": rate,
            "socket_drops": self.host.socket_drops - drops_before,
        }
