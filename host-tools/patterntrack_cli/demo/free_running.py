"""The free-running phase: every module's real patterntrackd locks on to phones that
fire on their own clocks, and the host tracks each emitter track its frames name.

Per module: render its emission scene (emission_scene), start patterntrackd on
``emissions:DIR`` with ``lock.emitters = "free-running"``, and on the host feed each
labelled dot frame through the host's pose loop (``session.PoseLoop``, as `track`
runs it): the chosen emission (``links.emission_dots``) to one Tracker per (module,
emitter track) with the frame's timing label, and a frame two tracked phones share
split between their tracks. Which phone an emitter track
is comes from the simulator's truth (the source's truth log: the emissions each
exposure held) until phones can be told apart on the wire (blink / identity work);
the errors are against the truth of that phone at the frame's scene step.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

from .cpu import CpuMeter
from .emission_scene import (
    CAMERAS,
    ORDERS,
    emission_scene_jobs,
    phone_emitters,
    render_emission_scenes,
    step_truth,
    steps_for,
    write_manifest,
)
from .pairs import PairTrack
from .scene import device_name
from .settings import DEVICE_ID_BASE, FREE_RUNNING_HOST_NICE, NAN3, NAN33
from .view import View, live_lines

LOCK_RUN_FRAMES = 10  # "locked": the first of this many locked frames in a row
SCENE_T0_S = 2.0  # scene time of the first step (the table scene's phones settle)


class TruthLog:
    """The emission source's truth log of one module, read as it grows: per exposure
    start (module clock ns) the step and the emissions the exposure held."""

    def __init__(self, path: Path):
        self.path = path
        self.by_timestamp: dict[int, dict] = {}
        self._offset = 0

    def get(self, timestamp_ns: int) -> dict | None:
        if timestamp_ns not in self.by_timestamp:
            self._read()
        return self.by_timestamp.get(timestamp_ns)

    def _read(self) -> None:
        if not self.path.exists():
            return
        with self.path.open("rb") as f:
            f.seek(self._offset)
            data = f.read()
        end = data.rfind(b"\n") + 1  # whole lines only: the writer may be mid-line
        for line in data[:end].splitlines():
            rec = json.loads(line)
            self.by_timestamp[int(rec["timestamp_ns"])] = rec
        self._offset += end


def brightest_phone(rec: dict | None) -> int | None:
    """The phone whose emission the exposure held most of (truth), None: none."""
    if not rec or not rec["lit"]:
        return None
    return int(max(rec["lit"], key=lambda e: e["weight"])["emitter"])


def first_lock(locked: list[tuple[float, bool]]) -> float | None:
    """Scene time of the first of LOCK_RUN_FRAMES locked frames in a row, s."""
    run = 0
    for k, (_, ok) in enumerate(locked):
        run = run + 1 if ok else 0
        if run == LOCK_RUN_FRAMES:
            return locked[k - LOCK_RUN_FRAMES + 1][0]
    return None


def track_free_running(demo, camera: str, order: str) -> dict:
    """Render, run and track; the result has the tracking phase's keys (summary) plus
    "free_running": lock and tracking figures per module and the emitter model."""
    import patterntrack as pt
    from patterntrack.links import emission_dots

    from .. import modules
    from ..session import PoseLoop, frame_dots

    args, n = demo.args, demo.n
    steps = steps_for(args.seconds)
    emitters = phone_emitters(n, demo.seed, ORDERS[order])
    streams, truth_logs, jobs = {}, {}, []
    for m in range(n):
        folder = demo.work / f"emissions-{device_name(m)}"
        truth_logs[m] = demo.work / f"truth-{device_name(m)}.jsonl"
        write_manifest(folder, m, emitters, steps, camera, demo.seed, truth_logs[m])
        jobs += emission_scene_jobs(m, n, folder, steps, SCENE_T0_S, demo.seed)
        streams[m] = folder
    render_emission_scenes(
        jobs,
        args.jobs,
        label=f"rendering emissions ({n} modules x {n - 1} phones x 4 phases, "
        f"{steps} steps of {args.seconds:g} s)",
    )
    truth_T = {m: step_truth(streams[m], steps) for m in range(n)}
    lattice = pt.PatternModel.builtin("iphone-lidar")
    model = lattice.select("all")  # the emitter rotates through all four phases
    # The demo's phones are bare projectors (device frame = projector frame): poses
    # are compared as T_ir_projector.
    loops = {m: PoseLoop(model, np.eye(4)) for m in range(n)}
    votes: dict[tuple[int, int], Counter] = defaultdict(Counter)  # (module, track) -> phones
    pairs = {(m, p): PairTrack(m, p, None) for m in range(n) for p in range(n) if m != p}
    logs = {m: TruthLog(truth_logs[m]) for m in range(n)}
    locked: dict[int, list] = {m: [] for m in range(n)}  # (scene s, locked) per frame
    posed: dict[int, list] = {m: [] for m in range(n)}  # (scene s, a pose) per frame
    frames_of: Counter = Counter()
    view = View()
    demo.host.forget_modules()
    demo.greeted.clear()
    procs = demo.processes.start_free_running(streams, CAMERAS[camera])
    # A module's camera does not wait: a trigger planned too late is skipped and the
    # camera stalls. On hardware each module has its own CPU; here the modules share
    # this machine with the host, so the host yields to them (its socket holds the
    # frames meanwhile; the latency figure then includes that wait).
    os.nice(FREE_RUNNING_HOST_NICE)
    sequences: dict[int, list] = {m: [] for m in range(n)}
    start = time.monotonic()
    received = 0
    last_sync = last_draw = 0.0
    timeout = 60 + 4 * args.seconds
    drained = False
    cpu = CpuMeter(procs)
    drops_before = demo.host.socket_drops
    try:
        while time.monotonic() - start < timeout:
            cpu.sample()
            alive = any(p.poll() is None for p in procs.values())
            demo.processes.check(procs)
            now = time.monotonic()
            if now - last_sync > (0.2 if now - start < 1 else 1.0):
                demo.host.request_time_sync()
                last_sync = now
            for mid, fr, t_rx in demo.host.poll(0.02):
                m = mid - DEVICE_ID_BASE
                if not 0 <= m < n:
                    continue
                rec = logs[m].get(int(fr.exposure_start_ns))
                if rec is None:
                    continue  # not this run's source (cannot happen) or the log lags
                received += 1
                cpu.on_frame(m, received)
                sequences[m].append((t_rx * 1e-9, fr.sequence))
                frames_of[m] += 1
                t_scene = float(rec["scene_s"])
                lock = fr.lock
                locked[m].append((t_scene, bool(lock is not None and lock.locked)))
                dots = frame_dots(fr, fr.exposure_start_ns * 1e-9)
                sel = emission_dots(lock, dots.bands)
                lit_phone = brightest_phone(rec)
                if sel.emitter is not None and lit_phone is not None:
                    votes[(m, sel.emitter)][lit_phone] += 1
                poses = {p.emitter_track: p for p in loops[m].update(dots)}
                t_pose = time.monotonic_ns()
                posed[m].append((t_scene, sel.emitter is not None and sel.emitter in poses))
                # The chosen emission's track (posed or not), and any other track a
                # collision split gave a pose.
                for track in dict.fromkeys([sel.emitter, *poses]):
                    if track is not None and votes[(m, track)]:
                        phone = votes[(m, track)].most_common(1)[0][0]
                    elif track == sel.emitter:
                        phone = lit_phone
                    else:
                        continue
                    if phone is None or phone == m:
                        continue  # nothing lit: a frame of no pair
                    est = poses.get(track)
                    pr = pairs[(m, phone)]
                    T = truth_T[m][int(rec["step"])].get(phone)
                    pr.times.append(t_scene)
                    pr.arrivals.append(t_rx * 1e-9)
                    pr.host_s.append((t_pose - t_rx) * 1e-9)
                    if demo.host.synced(mid):
                        exp_host = demo.host.to_host_ns(mid, fr.exposure_start_ns)
                        pr.latency_s.append((t_pose - exp_host) * 1e-9)
                        pr.link_s.append((t_rx - exp_host) * 1e-9)
                    else:
                        pr.latency_s.append(math.nan)
                        pr.link_s.append(math.nan)
                    ok = est is not None and T is not None
                    pr.true.append(T[:3, 3] if T is not None else NAN3)
                    pr.true_R.append(T[:3, :3] if T is not None else NAN33)
                    pr.est.append(est.T_ir_projector[:3, 3] if ok else NAN3)
                    pr.est_R.append(est.T_ir_projector[:3, :3] if ok else NAN33)
                    pr.last_position = est.T_ir_projector[:3, 3] if ok else pr.last_position
            if now - last_draw > 0.25 or not alive:
                last_draw = now
                progress = (now - start) / (args.seconds + 0.5)  # the source's scene time
                view.draw(live_lines(pairs, received, progress, start), force=not alive)
            if not alive and not drained:
                drained = True
            elif not alive:
                break
    finally:
        for p in procs.values():
            modules.stop(p)
    module_ms, host_ms = cpu.per_frame_ms(received)
    per_module = {}
    for m in range(n):
        t_first = locked[m][0][0] if locked[m] else None
        t_lock = first_lock(locked[m])
        after = [ok for t, ok in posed[m] if t_lock is not None and t >= t_lock]
        n_posed = sum(ok for _, ok in posed[m])
        per_module[device_name(m)] = {
            "frames": int(frames_of[m]),
            "locked_frames": int(sum(ok for _, ok in locked[m])),
            # from the module's first frame to the first of LOCK_RUN_FRAMES locked in a row
            "lock_s": None if t_lock is None or t_first is None else t_lock - t_first,
            "posed": int(n_posed),
            "posed_share": n_posed / frames_of[m] if frames_of[m] else 0.0,
            "posed_share_after_lock": sum(after) / len(after) if after else 0.0,
            "timed_frames": int(loops[m].timed_frames),
            "collision_frames": int(loops[m].collision_frames),
            "no_pose": dict(loops[m].reasons),
            "emitter_tracks": {
                str(track): {device_name(p): c for p, c in cnt.items()}
                for (mm, track), cnt in sorted(votes.items())
                if mm == m
            },
        }
    return {
        "pairs": pairs,
        "sequences": sequences,
        "received": received,
        "total": received,
        "elapsed": time.monotonic() - start,
        "module_cpu_ms": module_ms,
        "host_cpu_ms": host_ms,
        "socket_drops": demo.host.socket_drops - drops_before,
        "free_running": {"modules": per_module, "phones": emitters, "steps": steps},
    }
