"""The scene: phones around a table, and what each module's camera captures.

Each superframe every module looks in the slots of the phones it should see (and,
while the schedule settles, in its own); the simulator renders each capture with
the patterns of the phones emitting in that slot.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass

import numpy as np

from ..progress import map_with_progress, worker_step
from .settings import DEVICE_ID_BASE, SUPERFRAME_HZ, SURFACE


def device_name(i: int) -> str:
    return "phone-" + "ABCDEFGH"[i]


def module_id(i: int) -> int:
    return DEVICE_ID_BASE + i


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
