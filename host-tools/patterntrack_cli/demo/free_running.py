"""The free-running phase: every module's real patterntrackd locks on to phones that
fire on their own clocks, and the host tracks each emitter track its frames name.

Per module: render its emission scene (emission_scene), start patterntrackd on
``emissions:DIR`` with ``lock.emitters = "free-running"``, and on the host feed each
labelled dot frame through the host's pose loop (``session.PoseLoop``, as `track`
runs it): the chosen emission (``links.emission_dots``) to one Tracker per (module,
emitter track) with the frame's timing label, and a frame two tracked phones share
split between their tracks. The host names each emitter track after the phone whose
own AR stream moves the same way (``session.PhoneNames`` over the phone apps'
streams, phone_apps), as `track` does. The simulator's truth log (the emissions each
exposure held) only grades: each track's errors are against the truth of the phone
it is, and the host's names against that phone.
"""

from __future__ import annotations

import json
import math
import os
import re
import time
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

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
from .phone_apps import PhoneApps
from .receive import ReceiveLoop
from .scene import device_name, module_id
from .settings import FREE_RUNNING_HOST_NICE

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


class TrackIdentity:
    """The host's name for one emitter track, pose by pose (scene s, name or None)."""

    def __init__(self, first_pose_s: float):
        self.first_pose_s = first_pose_s
        self.names: list[tuple[float, str | None]] = []

    def add(self, t: float, name: str | None) -> None:
        self.names.append((t, name))

    def figures(self, truth: str, answer) -> dict:
        """The summary's figures against the phone the track truly is; `answer`: the
        identifier's last word on it (peer_identity.Identity)."""
        named = [(t, name) for t, name in self.names if name is not None]
        return {
            "identifier": {
                "motions": answer.motions,
                "mean_cost": answer.mean_cost if math.isfinite(answer.mean_cost) else None,
                "margin": answer.margin if math.isfinite(answer.margin) else None,
                "reason": answer.reason,
            },
            "poses": len(self.names),
            "named_poses": len(named),
            "named_wrong": sum(name != truth for _, name in named),
            "named_after_s": named[0][0] - self.first_pose_s if named else None,
            "named": named[-1][1] if named else None,
        }


def reasons_by_cause(reasons: dict[str, int]) -> dict[str, int]:
    """Frames without a pose by cause: each reason with its figures replaced by '#'
    ("rms 0.126 pitch" and "rms 0.2 pitch" are one cause)."""
    out: Counter = Counter()
    for why, count in reasons.items():
        out[re.sub(r"\d+(\.\d+)?", "#", why)] += count
    return dict(out.most_common())


def plans_applied(demo, mid: int) -> int:
    """Capture plans module `mid` acknowledged as applied."""
    from patterntrack import wire

    return sum(
        m == mid and a.acked_type == wire.MsgType.CAPTURE_PLAN and a.code == wire.Error.OK
        for m, a in demo.host.acks
    )


def track_free_running(demo, camera: str, order: str) -> dict:
    """Render, run and track; the result has the tracking phase's keys (summary) plus
    "free_running": lock and tracking figures per module and the emitter model."""
    import patterntrack as pt
    from patterntrack.links import OwnEmitterPlanner, emission_dots
    from patterntrack.sim.scenes import own_projector_extrinsic

    from ..module_link import module_hex
    from ..session import PhoneNames, PoseLoop, frame_dots, se3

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
        label=f"rendering emissions ({n} modules x {n} phones x 4 phases, "
        f"{steps} steps of {args.seconds:g} s)",
    )
    truth_T = {m: step_truth(streams[m], steps) for m in range(n)}
    lattice = pt.PatternModel.builtin("iphone-lidar")
    model = lattice.select("all")  # the emitter rotates through all four phases
    # The demo's phones are bare projectors (device frame = projector frame): poses
    # are compared as T_ir_projector; the pairing's T_phone_ir is the clip-on's.
    E = own_projector_extrinsic()  # T_ir_projector of a module's own phone's LiDAR
    T_ir_own = se3(E.R, E.t)
    T_phone_ir = np.linalg.inv(T_ir_own)
    loops = {m: PoseLoop(model, np.eye(4), {module_id(m): T_phone_ir}) for m in range(n)}
    apps = PhoneApps(n, demo.seed, SCENE_T0_S)
    names = PhoneNames(own_emitters={module_hex(module_id(m)): T_ir_own for m in range(n)})
    planner = OwnEmitterPlanner()  # each module is asked to leave its own phone out
    plans_sent: Counter = Counter()
    votes: dict[tuple[int, int], Counter] = defaultdict(Counter)  # (module, track) -> phones
    identity: dict[tuple[int, int], TrackIdentity] = {}
    pairs = {(m, p): PairTrack(m, p, None) for m in range(n) for p in range(n) if m != p}
    logs = {m: TruthLog(truth_logs[m]) for m in range(n)}
    locked: dict[int, list] = {m: [] for m in range(n)}  # (scene s, locked) per frame
    posed: dict[int, list] = {m: [] for m in range(n)}  # (scene s, a pose) per frame
    frames_of: Counter = Counter()
    demo.host.forget_modules()
    demo.greeted.clear()
    procs = demo.processes.start_free_running(streams, CAMERAS[camera])
    # A module's camera does not wait: a trigger planned too late is skipped and the
    # camera stalls. On hardware each module has its own CPU; here the modules share
    # this machine with the host, so the host yields to them (its socket holds the
    # frames meanwhile; the latency figure then includes that wait).
    os.nice(FREE_RUNNING_HOST_NICE)
    drops_before = demo.host.socket_drops
    loop = ReceiveLoop(demo, procs, pairs, 60 + 4 * args.seconds)

    def on_frame(m, mid, fr, t_rx) -> bool:
        rec = logs[m].get(int(fr.exposure_start_ns))
        if rec is None:
            return False  # not this run's source (cannot happen) or the log lags
        frames_of[m] += 1
        t_scene = float(rec["scene_s"])  # the exposure on the scene's clock
        lock = fr.lock
        locked[m].append((t_scene, bool(lock is not None and lock.locked)))
        apps.feed_until(names, t_scene)
        dots = frame_dots(fr, t_scene)
        sel = emission_dots(lock, dots.bands)
        lit_phone = brightest_phone(rec)
        if sel.emitter is not None and lit_phone is not None:
            votes[(m, sel.emitter)][lit_phone] += 1
        poses = {p.emitter_track: p for p in loops[m].update(dots, apps.pose_at(m, t_scene))}
        t_pose = time.monotonic_ns()
        # A pose of a peer: frames the lock spent on its own phone's LiDAR do not count.
        peer_posed = sel.emitter is not None and sel.emitter in poses and lit_phone != m
        posed[m].append((t_scene, peer_posed))
        for track, pose in poses.items():  # the host's own naming, from the streams
            name = names.name(pose, device_name(m))
            identity.setdefault((m, track), TrackIdentity(t_scene)).add(t_scene, name)
            plan = planner.observe(mid, track, name, device_name(m))
            if plan is not None:
                demo.host.modules.send_signed(mid, plan)
                planner.sent(mid, plan)
                plans_sent[m] += 1
        exposure = (
            demo.host.to_host_ns(mid, fr.exposure_start_ns) if demo.host.synced(mid) else None
        )
        # The chosen emission's track (posed or not), and any other track a collision
        # split gave a pose; each against the truth of the phone it is (the truth log:
        # the phone this exposure's chosen emission lit, so a track the lock moved to
        # another phone is graded against that one), once per phone: two tracks of one
        # phone (a track the lock started over) count as one frame of that pair, the
        # chosen emission's first.
        graded: set[int] = set()
        for track in dict.fromkeys([sel.emitter, *poses]):
            if track == sel.emitter and lit_phone is not None:
                phone = lit_phone  # the phone this exposure's chosen emission lit
            elif track is not None and votes[(m, track)]:
                phone = votes[(m, track)].most_common(1)[0][0]  # a split: its usual phone
            else:
                continue
            if phone is None or phone == m or phone in graded:
                continue  # nothing lit, its own phone, or this pair's frame is graded
            graded.add(phone)
            T = truth_T[m][int(rec["step"])].get(phone)
            est = poses.get(track)
            pairs[(m, phone)].record(
                t_scene,
                t_rx,
                t_pose,
                exposure,
                (T[:3, :3], T[:3, 3]) if T is not None else None,
                (est.T_ir_projector[:3, :3], est.T_ir_projector[:3, 3]) if est else None,
            )
        return True

    def progress(loop, now) -> float:
        return (now - loop.start) / (args.seconds + 0.5)  # the source's scene time

    loop.run(on_frame, progress)
    per_module = {}
    for m in range(n):
        t_first = locked[m][0][0] if locked[m] else None
        t_lock = first_lock(locked[m])
        after = [ok for t, ok in posed[m] if t_lock is not None and t >= t_lock]
        n_posed = sum(ok for _, ok in posed[m])
        tracks = sorted(track for mm, track in votes if mm == m)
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
            "capture_plans_sent": int(plans_sent[m]),
            "capture_plans_applied": plans_applied(demo, module_id(m)),
            "no_pose": reasons_by_cause(loops[m].reasons),
            "emitter_tracks": {
                str(track): {
                    "truth": {device_name(p): c for p, c in votes[(m, track)].items()},
                    **identity.get((m, track), TrackIdentity(0.0)).figures(
                        device_name(votes[(m, track)].most_common(1)[0][0]),
                        names.identifier.identify(f"{module_hex(module_id(m))}/emitter{track}"),
                    ),
                }
                for track in tracks
            },
        }
    return {
        **loop.result(),
        "total": loop.received,
        "socket_drops": demo.host.socket_drops - drops_before,
        "free_running": {"modules": per_module, "phones": emitters, "steps": steps},
    }
