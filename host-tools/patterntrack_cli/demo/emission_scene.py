"""Free-running phones: the emission scene folder each module's camera is simulated from.

Real phones fire their LiDAR on their own clocks (about 60 Hz, +-50 ppm, drifting),
one of four 144-dot phases per emission. No one knows in advance when a module's
exposure opens (its passive lock steers it), so the demo renders, per scene time
step (STEP_HZ), what the module's camera would see lit by each (phone, phase) alone,
and the scene lit by none; patterntrackd's ``emissions:DIR`` source
(firmware/src/sources/emission_scene_source.h) composes every exposure from those by
the firmware/sim camera and emitter timing models. The folder:

  manifest.json              camera timing preset, steps, each phone's emitter timing
  background/                ambient + noise at the camera's exposure, depth, plane
  emitter-<p>-phase-<k>/     phone p's phase k, one full pulse, signal above black

Every figure from a run on it is a simulator figure.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..progress import map_with_progress, worker_step
from .scene import device_name, projector_pose, viewer_pose
from .settings import SURFACE

STEP_HZ = 30.0  # scene geometry steps: each exposure takes the nearest one's
EXPOSURE_US = 1000.0  # the lock's exposure (docs/emitter-lock.md)
FRAME_US = 33333.333  # 30 FPS
PULSE_US = 100.0  # emitter pulse length (a parameter, not published)
TRAIN_SPACING_US = 2000.0
START_LEAD_S = 0.1  # scene time 0 is this long after the source starts
# The cameras the source can simulate: firmware/sim preset, daemon camera.sensor,
# lock.line_us, lock.sensor_rows_per_row and slot_clock.min_frame_us of the mode.
CAMERAS = {
    "imx296": ("imx296-trigger", "imx296", 14.815, 1088 / 360, 16119.0 + 2500.0),
    "ov5647": ("ov5647-1080p", "ov5647", 29.584, 3.0, 32660.0),
}
ORDERS = {"one-phase": "one-phase-per-cycle", "train": "four-phase-train"}


@dataclass(frozen=True)
class PhoneEmitter:
    """One phone's free-running emitter as the module clock sees it (firmware/sim
    EmitterTimingParams): cycle_hz * (1 + (offset + drift * minutes) 1e-6)."""

    phone: int
    cycle_hz: float
    clock_offset_ppm: float
    drift_ppm_per_min: float
    first_cycle_s: float  # scene time of cycle 0's first pulse
    order: str  # "one-phase-per-cycle" | "four-phase-train"
    phase_order: tuple[int, int, int, int]
    pulse_us: float = PULSE_US
    train_spacing_us: float = TRAIN_SPACING_US

    def manifest(self) -> dict:
        d = dataclasses.asdict(self)
        d["id"] = d.pop("phone")
        d["phase_order"] = list(self.phase_order)
        return d


def phone_emitters(n: int, seed: int, order: str) -> list[PhoneEmitter]:
    """Each phone's emitter: clock within +-50 ppm of the modules', drifting up to
    +-0.5 ppm a minute, a random start phase and a random first phase of the rotation."""
    rng = np.random.default_rng([seed & 0xFFFFFFFF, 53])
    out = []
    for p in range(n):
        first = int(rng.integers(4))
        out.append(
            PhoneEmitter(
                phone=p,
                cycle_hz=60.0,
                clock_offset_ppm=float(rng.uniform(-50, 50)),
                drift_ppm_per_min=float(rng.uniform(-0.5, 0.5)),
                first_cycle_s=float(rng.uniform(0, 1 / 60)),
                order=order,
                phase_order=tuple((first + k) % 4 for k in range(4)),
            )
        )
    return out


class EmissionStepScene:
    """A sim.scenes-compatible scene: module `module`'s view at every step, lit by
    phone `phone`'s pattern (None: by nothing)."""

    def __init__(self, module: int, n: int, phone: int | None, steps: int, t0: float, seed: int):
        from patterntrack.sim import study

        self.name = f"demo-table:{device_name(module)}:emissions"
        self.surface_name = SURFACE
        self.module, self.n, self.phone, self.steps, self.t0, self.seed = (
            module,
            n,
            phone,
            steps,
            t0,
            seed,
        )
        self.surface = study.surface_geometry(SURFACE)

    def frames(self, n_frames: int, seed: int, opts, sensor):
        from patterntrack.sim.scenes import Projector, SceneFrame

        H = opts.camera().height
        # inside every row's exposure of the dots-only render: one whole pulse
        pulse = 0.5 * ((H - 1) * sensor.row_time_s + sensor.exposure_s - opts.emitter.pulse_s)
        for k in range(min(n_frames, self.steps)):
            t = self.t0 + k / STEP_HZ
            projs = ()
            if self.phone is not None:
                T = projector_pose(self.phone, self.n, t, self.seed)
                projs = (Projector(device_name(self.phone), "peer", T, 0, pulse),)
            T_wv = viewer_pose(self.module, self.n, t, self.seed)
            yield SceneFrame(k, t, T_wv, self.surface, projs)


def render_emission_stream(job: dict) -> int:
    """Worker: one sub-folder of an emission scene (background, or one phone's phase)."""
    import patterntrack as pt
    from patterntrack.capture import CaptureWriter
    from patterntrack.sim import scenes
    from patterntrack.sim.render import Sensor

    phone, phase = job["phone"], job["phase"]
    scene = EmissionStepScene(job["module"], job["n"], phone, job["steps"], job["t0"], job["seed"])
    if phone is None:  # ambient and noise at the camera's exposure, the viewer's depth
        opts = scenes.SceneOptions(sensor=Sensor(exposure_s=EXPOSURE_US * 1e-6))
        model = None
    else:  # one full pulse of one phase, noise-free, signal above black (16-bit)
        opts = scenes.SceneOptions(noise=False, ambient=False, depth=False, bits=16)
        lattice = pt.PatternModel.builtin("iphone-lidar")
        model = lattice.select(lattice.phases[phase])
    sensor = opts.sensor_model()
    black = round(
        sensor.dark_current_e_s * sensor.exposure_s * sensor.gain_dn_per_e + sensor.black_level_dn
    ) << (16 - sensor.adc_bits)
    writer = CaptureWriter(job["folder"], opts.camera(), overwrite=True)
    for fr in scenes.simulate(scene, job["steps"], job["seed"], opts, model=model):
        image = fr.image
        if phone is not None:
            image = np.clip(image.astype(np.int32) - black, 0, 65535).astype(np.uint16)
        writer.write(fr.index, image, fr.depth_mm, fr.plane, fr.meta)
        worker_step()
    return job["steps"]


def emission_scene_jobs(module: int, n: int, folder: Path, steps: int, t0: float, seed: int):
    """The render jobs of one module's emission scene: its background, then every
    (peer, phase)."""
    base = {"module": module, "n": n, "steps": steps, "t0": t0, "seed": seed}
    jobs = [{**base, "phone": None, "phase": None, "folder": str(folder / "background")}]
    for p in range(n):  # its own phone's LiDAR lights the table beside its camera too
        for k in range(4):
            jobs.append(
                {**base, "phone": p, "phase": k, "folder": str(folder / f"emitter-{p}-phase-{k}")}
            )
    return jobs


def write_manifest(
    folder: Path,
    module: int,
    emitters: list[PhoneEmitter],
    steps: int,
    camera: str,
    seed: int,
    truth_log: Path,
) -> dict:
    """manifest.json of one module's emission scene (every phone, its own included)."""
    preset = CAMERAS[camera][0]
    m = {
        "format": "patterntrack-emission-scene",
        "camera": {
            "model": preset,
            "seed": seed * 16 + module + 1,
            "frame_duration_us": FRAME_US,
            "exposure_us": EXPOSURE_US,
        },
        "step_s": 1.0 / STEP_HZ,
        "steps": steps,
        "start_lead_s": START_LEAD_S,
        "emitters": [e.manifest() for e in emitters],
        "truth_log": str(truth_log),
    }
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "manifest.json").write_text(json.dumps(m, indent=1))
    return m


def render_emission_scenes(jobs: list[dict], workers: int, label: str | None) -> None:
    total = sum(j["steps"] for j in jobs)
    map_with_progress(render_emission_stream, jobs, workers, total, label, stream=sys.stdout)


def step_truth(folder: Path, steps: int) -> list[dict]:
    """Per step, T_viewer_projector (4x4) of every phone rendered in the scene, from
    the sub-folders' truth metadata: {phone: 4x4}."""
    out = [{} for _ in range(steps)]
    for sub in sorted(folder.glob("emitter-*-phase-0")):
        phone = int(sub.name.split("-")[1])
        for k in range(steps):
            meta = json.loads((sub / "frames" / f"{k:06d}.json").read_text())
            peers = meta["truth"]["peers"]
            if not peers:
                continue
            T = np.eye(4)
            T[:3, :3] = np.array(peers[0]["T_viewer_projector"]["R"])
            T[:3, 3] = np.array(peers[0]["T_viewer_projector"]["t"])
            out[k][phone] = T
    return out


def steps_for(seconds: float) -> int:
    return int(math.ceil(seconds * STEP_HZ)) + 1
