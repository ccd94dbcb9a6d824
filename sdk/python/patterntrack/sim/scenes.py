"""Named scenes and the frame simulator that turns them into capture folders.

Scenes (``scene_by_name``):

- ``table``  the demo: two phones over a wood table. The viewer phone (IR module
  clipped on) is hand-held ~1 m from the table at 60 deg with a slow sway; the
  peer phone projects from 0.5-1.5 m in the study's serpentine orbit.
- ``wall``   a white wall seen head-on from 1 m, the peer projecting onto it.
- ``study:<surface>:<angle>:<distance>``  one cell of the paper's study grid
  (see ``sim.study``), e.g. ``study:concrete-sidewalk:30:1.5``.

``SceneOptions`` switch the effects: noise, partial patterns (the peer's pulse
falls across the rolling-shutter readout), a colliding second peer in the same
slot, the viewer's own LiDAR pattern, occluders (a cup on the surface and a
hand passing through the beam), stray reflections (outliers), lens distortion,
depth maps, 8/16-bit output.

Custom scenes: ``simulate`` accepts any object with ``name``, ``surface_name``
(a ``sim.render`` preset) and ``frames(n_frames, seed, options, sensor)`` yielding
``SceneFrame`` records (viewer pose, surface, ``Projector`` list, occluders); the
first projector is the one the frame was captured for (its slot and pulse set
the metadata).

``simulate`` yields ``SimFrame`` records (image, depth, plane, metadata with
truth in the schema of ``patterntrack.capture``); ``write_simulation`` writes
them as a capture folder. Everything is deterministic given (scene, options,
seed): frame i draws its noise from its own stream, so any prefix of a run is
identical to a shorter run.
"""

from __future__ import annotations

import json
import math
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import data_path
from ..camera import Camera
from ..capture import CaptureWriter
from . import study
from .depth import T_IR_PHONECAM_NOMINAL, DepthModel, arkit_depth, misaligned_extrinsic
from .geometry import Pose, SphereOccluder, Surface, rotation_about, visible_dots
from .render import (
    Emitter,
    Sensor,
    Spots,
    ambient_electrons,
    dot_covariances,
    dot_electrons,
    expose,
    render_spots,
    row_weights,
    surface_preset,
)

__all__ = [
    "SceneOptions",
    "Projector",
    "SceneFrame",
    "Scene",
    "SimFrame",
    "scene_by_name",
    "scene_names",
    "simulate",
    "write_simulation",
    "own_projector_extrinsic",
    "MODULE_CLOCK_OFFSET_S",
]

# The module clock has been running for a while when a capture starts.
MODULE_CLOCK_OFFSET_S = 1000.0

DISTORTIONS = ("none", "radial", "fisheye")


@dataclass(frozen=True)
class SceneOptions:
    """Effects of a simulation run (defaults: the plain, noisy, full-pattern case)."""

    noise: bool = True
    ambient: bool = True
    partial: bool = False
    collision: bool = False
    own_pattern: bool = False
    occluder: bool = False
    outliers: bool = False
    distortion: str = "none"  # "none" | "radial" | "fisheye"
    depth: bool = True
    bits: int = 8
    device: str = "iphone-13-pro"  # the viewer phone (own-pattern extrinsic)
    sensor: Sensor | None = None  # override the sensor model entirely
    emitter: Emitter = field(default_factory=Emitter)
    # rms angular error (rad) of each real emitter's dots against the pattern model:
    # every phone's diffractive element differs a little from the published model
    model_error_rad: float = 0.0
    focus_m: float | None = None  # lens focus distance for defocus blur (None: in focus)

    def __post_init__(self) -> None:
        if self.focus_m is not None and not (self.focus_m > 0 and math.isfinite(self.focus_m)):
            raise ValueError(f"focus_m must be > 0, got {self.focus_m}")
        if not (self.model_error_rad >= 0 and math.isfinite(self.model_error_rad)):
            raise ValueError(f"model_error_rad must be >= 0, got {self.model_error_rad}")
        if self.distortion not in DISTORTIONS:
            raise ValueError(f"distortion must be one of {DISTORTIONS}, got {self.distortion!r}")
        if self.bits not in (8, 16):
            raise ValueError(f"bits must be 8 or 16, got {self.bits}")

    def camera(self) -> Camera:
        if self.distortion == "radial":
            # barrel distortion of a small wide lens: ~ -8 % at the image corners
            return Camera.module_ir((-0.28, 0.09, 0.0005, -0.0003, -0.012))
        if self.distortion == "fisheye":
            # an equidistant lens with the same 53.5 deg horizontal field
            return Camera(640, 360, 685.0, 685.0, 319.5, 179.5, "fisheye", (0.02, -0.01, 0.003, 0))
        return Camera.module_ir()

    def sensor_model(self) -> Sensor:
        return self.sensor or Sensor(output_bits=self.bits, focus_distance_m=self.focus_m)


@dataclass(frozen=True)
class Projector:
    """One pattern source in a frame."""

    id: str
    role: str  # "peer" | "own" | "collision"
    T_world_projector: Pose
    slot: int
    pulse_start_s: float  # emission window start, from the first row's exposure start


@dataclass(frozen=True)
class SceneFrame:
    """The geometry of one frame of a scene (no rendering)."""

    index: int
    time_s: float  # scene time at which the captured slot's emission window opens, s
    T_world_viewer: Pose
    surface: Surface
    projectors: tuple
    occluders: tuple = ()


def own_projector_extrinsic(device: str = "iphone-13-pro") -> Pose:
    """T_viewer_projector of the viewer phone's own LiDAR (IR frame), from the clip-on
    extrinsic T_ir_phonecam and patterns/devices.json's T_device_projector."""
    devices = json.loads(Path(data_path("devices.json")).read_text())["devices"]
    if device not in devices:
        raise ValueError(f"unknown device {device!r}; one of {', '.join(sorted(devices))}")
    return T_IR_PHONECAM_NOMINAL @ Pose.from_dict(devices[device]["T_device_projector"])


class Scene:
    """A named scene: a study cell plus how the viewer moves."""

    def __init__(self, name: str, cell: study.StudyCell, viewer_sway: bool = False) -> None:
        self.name = name
        self.cell = cell
        self.viewer_sway = viewer_sway

    @property
    def surface_name(self) -> str:
        return self.cell.surface

    def frames(self, n_frames: int, seed: int, opts: SceneOptions, sensor: Sensor):
        """Yield SceneFrames (geometry only)."""
        rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 7])
        peer2_seed = int(seed) + 7919
        H = opts.camera().height
        full_lo = (H - 1) * sensor.row_time_s
        full_hi = sensor.exposure_s - opts.emitter.pulse_s
        if full_hi < full_lo:
            raise ValueError(
                "sensor exposure is too short to capture a whole pattern: need "
                f">= {(full_lo + opts.emitter.pulse_s) * 1e3:.2f} ms"
            )
        nominal = 0.5 * (full_lo + full_hi)
        sway = rng.uniform(0, 2 * math.pi, 6)
        own = own_projector_extrinsic(opts.device) if opts.own_pattern else None
        frames = study.cell_frames(self.cell, seed, n_frames)
        frames2 = study.cell_frames(self.cell, peer2_seed, n_frames) if opts.collision else None
        cup = None
        if opts.occluder:
            s0 = study.surface_geometry(self.cell.surface)
            c = study.view_target(self.cell) + 0.06 * s0.u - 0.04 * s0.v + 0.045 * s0.normal
            cup = SphereOccluder(c, 0.045)
        for f in frames:
            T_wv = f.T_world_viewer
            if self.viewer_sway:
                t = f.timestamp_s
                a = 0.004 * np.sin(2 * math.pi * np.array([0.3, 0.23, 0.17]) * t + sway[:3])
                w = 2 * math.pi * np.array([0.21, 0.27, 0.13])
                r = np.radians(0.5) * np.sin(w * t + sway[3:])
                dR = rotation_about([1, 0, 0], r[0]) @ rotation_about([0, 1, 0], r[1])
                T_wv = Pose(T_wv.R @ dR @ rotation_about([0, 0, 1], r[2]), T_wv.t + a)
            if opts.partial:
                p0 = rng.uniform(-0.75 * opts.emitter.pulse_s, full_lo - 0.5e-3)
            else:
                rng.uniform()  # keep the stream aligned across options
                p0 = nominal
            projs = [Projector("peer-1", "peer", f.T_world_projector, 0, p0)]
            if frames2 is not None:
                f2 = next(frames2)
                p2 = p0 + rng.uniform(-0.3e-3, 0.3e-3)
                if not opts.partial:
                    p2 = min(max(p2, full_lo), full_hi)
                projs.append(Projector("peer-2", "collision", f2.T_world_projector, 0, p2))
            if own is not None:
                projs.append(Projector("own", "own", T_wv @ own, 0, p0))
            occ = ()
            if cup is not None:
                # a hand crossing the peer's beam ~35 % of the way to the surface
                T_wp = f.T_world_projector
                hit = study.view_target(self.cell)
                side = np.cross(T_wp.axis, f.surface.normal)
                side = side / max(np.linalg.norm(side), 1e-9)
                swing = 0.25 * math.sin(2 * math.pi * 0.15 * f.timestamp_s + sway[0])
                hand = T_wp.t + 0.35 * (hit - T_wp.t) + swing * side
                occ = (cup, SphereOccluder(hand, 0.04))
            yield SceneFrame(f.index, f.timestamp_s, T_wv, f.surface, tuple(projs), occ)


def scene_names() -> list[str]:
    return ["table", "wall"] + [f"study:{c.key}" for c in study.study_cells()]


def scene_by_name(name: str) -> Scene:
    """'table', 'wall' or 'study:<surface>:<angle>:<distance>' (ValueError otherwise)."""
    if name == "table":
        return Scene("table", study.StudyCell("wood-table", "60", 1.0), viewer_sway=True)
    if name == "wall":
        return Scene("wall", study.StudyCell("white-wall", "0", 1.0))
    if name.startswith("study:"):
        return Scene(name, study.StudyCell.parse(name[len("study:") :]))
    raise ValueError(
        f"unknown scene {name!r}: use 'table', 'wall' or 'study:<surface>:<angle>:<distance>' "
        f"(surfaces: {', '.join(study.SURFACES)})"
    )


@dataclass
class SimFrame:
    """One simulated frame, ready for CaptureWriter.write."""

    index: int
    image: np.ndarray
    depth_mm: np.ndarray | None
    plane: dict
    meta: dict
    clean_e: np.ndarray  # noise-free electrons (for tests and figures)
    geometry: SceneFrame


_RAY_CACHE: dict = {}


def _pixel_rays(camera: Camera) -> np.ndarray:
    key = json.dumps(camera.to_dict(), sort_keys=True)
    if key not in _RAY_CACHE:
        _RAY_CACHE.clear()
        _RAY_CACHE[key] = camera.pixel_rays()
    return _RAY_CACHE[key]


def _emitter_rays(model, projector_id: str, seed: int, sigma: float) -> np.ndarray:
    """The rays a real emitter sends: the model's, each tilted by a fixed random
    error of rms `sigma` radians (per projector and seed, the same every frame)."""
    rays = np.asarray(model.rays, dtype=np.float64)
    if sigma == 0:
        return rays
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 17, zlib.crc32(projector_id.encode())])
    e1 = np.cross(rays, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(rays, e1)
    # two perpendicular components of sigma / sqrt(2) each: rms total angle = sigma
    a = rng.normal(0.0, sigma / math.sqrt(2), (len(rays), 2))
    out = rays + a[:, :1] * e1 + a[:, 1:] * e2
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def _lit_rows(rows: np.ndarray, H: int):
    lit = np.flatnonzero(rows > 1e-6)
    if len(lit) == H and rows.min() > 1 - 1e-9:
        return None
    if len(lit) == 0:
        return [0, -1]
    return [int(lit[0]), int(lit[-1])]


def _r(a, nd=6):
    return np.round(np.asarray(a, dtype=np.float64), nd).tolist()


def simulate(
    scene: Scene | str,
    n_frames: int,
    seed: int = 0,
    options: SceneOptions | None = None,
    model=None,
) -> Iterator[SimFrame]:
    """Render n_frames of a scene (deterministic by seed); see module docstring."""
    import patterntrack as pt

    if isinstance(scene, str):
        scene = scene_by_name(scene)
    opts = options or SceneOptions()
    if model is None:  # the emitter shows one phase per frame: the model's default one
        lattice = pt.PatternModel.builtin("iphone-lidar")
        model = lattice.select(lattice.default_phase)
    camera = opts.camera()
    sensor = opts.sensor_model()
    emitter = opts.emitter
    preset = surface_preset(scene.surface_name)
    rays_px = _pixel_rays(camera)
    H = camera.height
    depth_model = DepthModel()
    # the clip-on's calibration error is fixed for a session
    T_vc_true = misaligned_extrinsic(
        np.random.default_rng([int(seed) & 0xFFFFFFFF, 13]), depth_model
    )
    amb_key = None
    for sf in scene.frames(n_frames, seed, opts, sensor):
        rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 11, sf.index])
        T_wv = sf.T_world_viewer
        T_vw = T_wv.inverse()
        spots, peers = [], []
        for pr in sf.projectors:
            vis = visible_dots(
                model,
                pr.T_world_projector,
                sf.surface,
                T_wv,
                camera,
                sf.occluders,
                margin_px=-4,
                rays=_emitter_rays(model, pr.id, seed, opts.model_error_rad),
            )
            e = dot_electrons(
                vis, sf.surface, preset, pr.T_world_projector, T_wv, camera, sensor, emitter
            )
            cov = dot_covariances(
                vis, sf.surface, pr.T_world_projector, T_wv, camera, sensor, emitter
            )
            rows = row_weights(H, sensor, pr.pulse_start_s, emitter.pulse_s)
            spots.append(Spots(vis.pixels, cov, e, rows))
            peers.append((pr, vis, rows))
        outliers = np.zeros((0, 2))
        if opts.outliers:
            k = rng.poisson(1.5)
            outliers = np.column_stack(
                [rng.uniform(0, camera.width - 1, k), rng.uniform(0, H - 1, k)]
            )
            sig = rng.uniform(0.6, 1.6, k)
            cov = np.zeros((k, 2, 2))
            cov[:, 0, 0] = cov[:, 1, 1] = sig**2
            spots.append(Spots(outliers, cov, rng.uniform(200, 4000, k)))
        dots_e, truths = render_spots(camera, spots)
        if opts.ambient:
            # A static viewer (the study's tripod) sees the same ambient every frame.
            key = (T_wv.R.tobytes(), T_wv.t.tobytes(), id(sf.surface), not sf.occluders)
            if key != amb_key or sf.occluders:
                amb = ambient_electrons(
                    camera, sensor, T_wv, sf.surface, preset, sf.occluders, rays_px
                )
                amb_key = key
        else:
            amb = np.full((H, camera.width), sensor.dark_current_e_s * sensor.exposure_s)
        exp = expose(dots_e + amb, sensor, rng if opts.noise else None, truths)
        depth_mm = None
        if opts.depth:
            depth_mm, _, _ = arkit_depth(
                camera,
                T_wv,
                sf.surface,
                sf.occluders,
                rng,
                depth_model,
                noise=opts.noise,
                T_viewer_phonecam=T_vc_true,
            )
        plane = sf.surface.plane.transformed(T_vw).to_dict()
        peer_truth = []
        for (pr, vis, rows), tr in zip(peers, truths):
            inside = camera.in_image(vis.pixels) & (tr.energy_e > 0)
            sat = exp.saturated[tr.peak_pixel[:, 1], tr.peak_pixel[:, 0]]
            T_vp = T_vw @ pr.T_world_projector
            peer_truth.append(
                {
                    "id": pr.id,
                    "role": pr.role,
                    "pattern": model.name,
                    "slot": pr.slot,
                    "T_viewer_projector": {"R": _r(T_vp.R, 12), "t": _r(T_vp.t, 9)},
                    "lit_rows": _lit_rows(rows, H),
                    "dots": {
                        "ids": vis.ids[inside].tolist(),
                        "pixels": _r(vis.pixels[inside]),
                        "centroids": _r(tr.centroid[inside]),
                        "points": _r(vis.points_viewer[inside], 9),
                        "peak_snr": _r(tr.peak_snr[inside], 3),
                        "peak_e": _r(tr.peak_e[inside], 2),
                        "saturated": sat[inside].tolist(),
                    },
                }
            )
        partial = any(p["lit_rows"] is not None for p in peer_truth)
        truth = {
            "source": "patterntrack.sim",
            "scene": scene.name,
            "seed": int(seed),
            "scene_time_s": sf.time_s,
            "T_world_viewer": {"R": _r(T_wv.R, 12), "t": _r(T_wv.t, 9)},
            "plane": {"n": _r(plane["n"], 12), "d": round(plane["d"], 9)},
            "flags": {
                "partial": partial,
                "collision": any(p.role == "collision" for p in sf.projectors),
                "own_pattern": any(p.role == "own" for p in sf.projectors),
                "occluded": bool(sf.occluders),
                "noise": opts.noise,
                "outliers": bool(len(outliers)),
            },
            "outliers": _r(outliers, 3),
            "peers": peer_truth,
        }
        lead = sf.projectors[0] if sf.projectors else None
        meta = {
            # exposure start on the module clock: the captured emitter's window opens
            # at scene time sf.time_s, pulse_start_s after the first row starts
            "timestamp_s": round(
                MODULE_CLOCK_OFFSET_S + sf.time_s - (lead.pulse_start_s if lead else 0.0), 9
            ),
            "exposure_s": sensor.exposure_s,
            "row_time_s": sensor.row_time_s,
            "slot": lead.slot if lead else None,
            "analog_gain": round(sensor.gain_dn_per_e * sensor.full_well_e / 1023, 4),
            "bits": sensor.output_bits,
            "truth": truth,
        }
        yield SimFrame(sf.index, exp.image, depth_mm, plane, meta, exp.clean_e, sf)


def write_simulation(
    out,
    scene: Scene | str,
    n_frames: int,
    seed: int = 0,
    options: SceneOptions | None = None,
    overwrite: bool = False,
) -> Path:
    """Simulate and write a capture folder; returns its path."""
    opts = options or SceneOptions()
    writer = CaptureWriter(out, opts.camera(), overwrite=overwrite)
    for fr in simulate(scene, n_frames, seed, opts):
        writer.write(fr.index, fr.image, fr.depth_mm, fr.plane, fr.meta)
    return Path(out)
