"""`patterntrack bench`: yield, accuracy and speed of the pose estimator and the
tracker on the simulator's study grid (sim.study via sim.scenes: 54 cells,
hand-held serpentine projector trajectories with any roll, a cup and a hand
occluding the beam).

The bench adds only the measurement model on top of the simulator's geometry:
- pixel noise (default 0.3 px) on each visible dot's pixel, re-cast through the
  camera model;
- depth noise along the viewer ray, sigma = 3 mm + 0.4 % of range (defaults);
- stray points (reflections, other dots): Poisson, default mean 3 per frame, on
  the surface inside the viewer's image.

The peer's emitter shows the dots of the phases --phases names (default: the
model's default phase, one phase per frame; 'all': the whole lattice; 'cycle': the
phases a 60 Hz emitter lights during each frame's exposure, sim.emitter_timing),
optionally with its geometry --emitter-error away from the SDK's model
(sim.emitter_geometry). The SDK estimates with the built-in model (the whole
lattice) unless --model-phase names one phase.

Frames with at least 12 visible peer dots count. A frame's pose is good when it
is within 10 cm and 5 deg of the truth. Times are the C++ solver's CPU time per
call on the calling thread (one core; robust to other load on the machine),
median over frames.

`patterntrack bench --independent` runs the robustness bench instead
(patterntrack.robustness: scenes drawn by separate code with broader ranges);
`--report` runs it on the seeds reserved for reported figures.
"""

from __future__ import annotations

import json
import math
import time

import numpy as np
from patterntrack.robustness.bench import angle_deg, summary_stats

from .cli import CommandError


def register(sub) -> None:
    p = sub.add_parser(
        "bench",
        help="pose estimator and tracker benchmark on the simulated study grid",
        description=(
            "Run the pose estimator (full single-frame search) and the tracker on simulated "
            "study-grid sessions with noise, outliers and occlusion; print yield, position and "
            "angular errors, time per frame, and the least-squares reference with the true "
            "correspondences."
        ),
    )
    p.add_argument("--frames", type=int, default=40, help="consecutive frames per cell (30 FPS)")
    p.add_argument("--cells", default="all", help="'all' or comma-separated surface:angle:distance")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--pixel-noise", type=float, default=0.3, help="pixels (default 0.3)")
    p.add_argument("--depth-noise", type=float, default=0.003, help="metres (default 0.003)")
    p.add_argument(
        "--depth-noise-rel", type=float, default=0.004, help="share of range (default 0.004)"
    )
    p.add_argument("--outliers", type=float, default=3.0, help="mean stray points per frame")
    p.add_argument("--no-occluder", action="store_true", help="no cup and hand in the beam")
    p.add_argument("--min-dots", type=int, default=12, help="frames counted (default 12 dots)")
    p.add_argument("--per-cell", action="store_true", help="also print yield per cell")
    p.add_argument(
        "--option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="estimator or tracker option (a PoseOptions field, repeatable), "
        "e.g. thorough_max_squares=48",
    )
    p.add_argument(
        "--phases",
        default="default",
        help="phases the emitter shows per frame: 'default' (the model's default phase), "
        "an index 0-3, a mix such as '0+1', 'all' (the whole lattice) or 'cycle' (its timing)",
    )
    p.add_argument(
        "--emitter-error",
        default="0,0",
        metavar="STRUCT,RANDOM",
        help="emitter geometry away from the SDK's model, mrad RMS: structured (minigrid "
        "turns and gaps), random per dot (default 0,0)",
    )
    p.add_argument("--model-phase", default="all", help="selection the SDK estimates with")
    p.add_argument("--cycle-hz", type=float, default=60.0, help="'cycle': emitter cycle, Hz")
    p.add_argument(
        "--phases-per-cycle", type=int, default=1, help="'cycle': 1 or 4 emissions per cycle"
    )
    p.add_argument(
        "--exposure-ms", type=float, default=10.0, help="'cycle': exposure per frame, ms"
    )
    p.add_argument(
        "--timing-label", action="store_true", help="'cycle': pass the tracker the timing label"
    )
    p.add_argument("--json", metavar="PATH", help="also write the figures as JSON")
    g = p.add_argument_group("independent scenes (patterntrack.robustness)")
    g.add_argument(
        "--independent",
        action="store_true",
        help="run the robustness bench on independently drawn scenes instead of the study grid",
    )
    g.add_argument(
        "--report",
        action="store_true",
        help="with --independent: use the seeds reserved for reported figures (1000-1999, "
        "default 1000) and the shipped options; tuning runs refuse those seeds",
    )
    g.add_argument("--scenes", type=int, default=600, help="single-frame scenes (default 600)")
    g.add_argument("--sequences", type=int, default=20, help="tracked sequences (default 20)")
    g.add_argument(
        "--sequence-frames", type=int, default=60, help="frames per sequence (default 60, 2 s)"
    )
    p.set_defaults(func=run)


def _run_independent(args, est_opts: dict) -> int:
    import patterntrack as pt
    from patterntrack.robustness import bench as rb
    from patterntrack.robustness.seeds import DEFAULT_REPORT_SEED

    seed = DEFAULT_REPORT_SEED if args.report and args.seed == 0 else args.seed
    if min(args.scenes, args.sequences, args.sequence_frames) < 0:
        raise CommandError("--scenes, --sequences and --sequence-frames must be >= 0")
    model = pt.PatternModel.builtin("iphone-lidar")
    # The simulated emitter shows the model's default phase (sim/scenes.py).
    model = model.select(model.default_phase)
    try:
        res = rb.run_bench(
            model,
            seed,
            report=args.report,
            frames=args.scenes,
            sequences=args.sequences,
            sequence_frames=args.sequence_frames,
            min_dots=args.min_dots,
            options=est_opts or None,
        )
    except ValueError as e:
        raise CommandError(str(e)) from None
    rb.print_figures(res)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=1)
    return 0


class _Measure:
    """Noise and outliers on the simulator's noise-free visible dots (viewer frame)."""

    def __init__(self, camera, args, rng: np.random.Generator) -> None:
        self.camera = camera
        self.args = args
        self.rng = rng

    def __call__(self, vis, surface_viewer):
        a, rng, cam = self.args, self.rng, self.camera
        k = len(vis)
        pts = np.empty((0, 3))
        if k:
            px = vis.pixels + rng.normal(0.0, a.pixel_noise, (k, 2))
            rays = cam.unproject(px)
            bad = ~np.isfinite(rays).all(axis=1)
            rays[bad] = vis.points_viewer[bad] / np.linalg.norm(
                vis.points_viewer[bad], axis=1, keepdims=True
            )
            rng_v = np.linalg.norm(vis.points_viewer, axis=1)
            sigma = a.depth_noise + a.depth_noise_rel * rng_v
            pts = rays * (rng_v + rng.normal(0.0, 1.0, k) * sigma)[:, None]
        ids = vis.ids.astype(np.int64)
        n_out = int(rng.poisson(a.outliers)) if a.outliers > 0 else 0
        if n_out:
            px = rng.uniform([0, 0], [cam.width, cam.height], (n_out, 2))
            rays = cam.unproject(px)
            n, d = surface_viewer
            den = rays @ n
            with np.errstate(divide="ignore", invalid="ignore"):
                lam = d / den
            ok = np.isfinite(lam) & (lam > 0.1) & (lam < 20.0)
            if ok.any():
                r = lam[ok]
                noisy = r + rng.normal(0.0, 1.0, r.size) * (a.depth_noise + a.depth_noise_rel * r)
                pts = np.vstack([pts, rays[ok] * noisy[:, None]])
                ids = np.concatenate([ids, -np.ones(int(ok.sum()), dtype=np.int64)])
        order = rng.permutation(len(ids))
        return pts[order], ids[order]


class _RayModel:
    """The dots an emitter lights in one frame (a subset of the lattice's rays)."""

    def __init__(self, rays: np.ndarray) -> None:
        self.rays = rays


def _phase_spec(spec: str, lattice) -> list[int] | None:
    """Phases of a fixed --phases value (None: 'cycle')."""
    if spec == "cycle":
        return None
    if spec == "default":
        return list(lattice.select(lattice.default_phase).phase_indices)
    if spec == "all":
        return list(lattice.lattice_phase_indices)
    try:
        phases = sorted({int(k) for k in spec.split("+")})
    except ValueError:
        raise CommandError(
            f"--phases: expected default, all, cycle or e.g. 0+1, got {spec!r}"
        ) from None
    if not set(phases) <= set(lattice.lattice_phase_indices):
        raise CommandError(f"--phases: the model has phases {lattice.lattice_phase_indices}")
    return phases


def run(args) -> int:
    import zlib

    import patterntrack as pt
    from patterntrack._core import refine_pose_with_matches
    from patterntrack.sim import emitter_geometry, emitter_timing, geometry, render, scenes, study

    if args.frames < 1:
        raise CommandError("--frames must be >= 1")
    cells = study.study_cells()
    if args.cells != "all":
        try:
            cells = [study.StudyCell.parse(c) for c in args.cells.split(",")]
        except ValueError as e:
            raise CommandError(str(e)) from None
    est_opts = {}
    for kv in args.option:
        k, sep, v = kv.partition("=")
        try:
            est_opts[k] = float(v)
        except ValueError:
            raise CommandError(f"--option must be KEY=NUMBER, got {kv!r}") from None
        if not sep:
            raise CommandError(f"--option must be KEY=NUMBER, got {kv!r}")
    if args.report and not args.independent:
        raise CommandError("--report goes with --independent")
    if args.independent:
        return _run_independent(args, est_opts)
    lattice = pt.PatternModel.builtin("iphone-lidar", "all")
    try:
        model = pt.PatternModel.builtin("iphone-lidar", args.model_phase)
        pt.estimate_pose(np.array([[0.0, 0.0, 1.0]] * 5), model, est_opts or None)
    except ValueError as e:
        raise CommandError(str(e)) from None
    fixed_phases = _phase_spec(args.phases, lattice)
    try:
        err_struct, err_random = (float(v) for v in args.emitter_error.split(","))
    except ValueError:
        raise CommandError("--emitter-error must be STRUCT,RANDOM in mrad") from None
    # Model dot id of each lattice dot (-1: not in the SDK's selection).
    to_model = -np.ones(len(lattice), dtype=np.int64)
    to_model[np.asarray(model.grid_index)[:, 0]] = np.arange(len(model))
    lattice_phase = np.asarray(lattice.phase_index)
    timing = emitter_timing.EmitterTiming(
        cycle_hz=args.cycle_hz, phases_per_cycle=args.phases_per_cycle
    )
    opts = scenes.SceneOptions(occluder=not args.no_occluder)
    camera = opts.camera()
    sensor = render.Sensor()
    rng = np.random.default_rng(args.seed)
    measure = _Measure(camera, args, rng)

    full_pe, full_ae, full_t, full_good, full_ok = [], [], [], 0, 0
    trk_pe, trk_ae, trk_good, trk_ok, trk_fast_t, trk_all_t = [], [], 0, 0, [], []
    ls_pe, ls_ae = [], []
    amb_wrong, amb_right = [], []
    fail_kinds = {"twin": 0, "shift": 0, "far": 0, "none": 0}
    eligible, frames_total = 0, 0
    per_cell = []
    resolve_s, phase_shown = [], {}
    trk_ae_resolved = []
    t_start = time.perf_counter()
    for cell in cells:
        scene = scenes.scene_by_name("study:" + cell.key)
        tracker = pt.Tracker(model, est_opts or None)
        c_elig = c_good = c_tgood = 0
        cell_rng = np.random.default_rng([args.seed, 23, zlib.crc32(cell.key.encode())])
        rays = np.asarray(lattice.rays)
        if err_struct > 0 or err_random > 0:
            rays = emitter_geometry.real_emitter_rays(lattice, cell_rng, err_struct, err_random)
        # The emitter free-runs: its clock starts anywhere against the camera's.
        clock = float(cell_rng.uniform(0.0, 4.0 / args.cycle_hz))
        resolved_at, t_first = None, None
        for sf in scene.frames(args.frames, args.seed, opts, sensor):
            frames_total += 1
            proj = sf.projectors[0]
            T_vw = sf.T_world_viewer.inverse()
            T_vp = T_vw @ proj.T_world_projector
            label = None
            if fixed_phases is None:
                start = sf.time_s + clock
                shown = emitter_timing.visible_phases(
                    timing.weights(start, 1e-3 * args.exposure_ms)
                )
                emission = timing.label(start, 1e-3 * args.exposure_ms)
                if args.timing_label and emission is not None:
                    label = (0, emission)
            else:
                shown = fixed_phases
            key = "+".join(map(str, shown)) or "none"
            phase_shown[key] = phase_shown.get(key, 0) + 1
            lit = np.flatnonzero(np.isin(lattice_phase, shown) & (to_model >= 0))
            vis = geometry.visible_dots(
                _RayModel(rays[lit]),
                proj.T_world_projector,
                sf.surface,
                sf.T_world_viewer,
                camera,
                sf.occluders,
            )
            vis.ids = to_model[lit[vis.ids]]
            plane_n = T_vw.R @ sf.surface.normal
            plane_d = float(plane_n @ T_vw.apply(sf.surface.center))
            pts, ids = measure(vis, (plane_n, plane_d))
            ts = sf.time_s
            trk_est = tracker.update(pts, ts, label) if len(pts) else None
            if t_first is None:
                t_first = ts
            if trk_est is not None and trk_est.ok:
                if tracker.phase_resolved and resolved_at is None:
                    resolved_at = ts
                elif not tracker.phase_resolved:
                    resolved_at = None
            if len(vis) < args.min_dots:
                continue
            eligible += 1
            c_elig += 1
            est = pt.estimate_pose(pts, model, est_opts or None)
            full_t.append(est.cpu_time_s)
            if not est.ok:
                fail_kinds["none"] += 1
            else:
                full_ok += 1
                pe = float(np.linalg.norm(est.t - T_vp.t))
                ae = angle_deg(est.R, T_vp.R)
                full_pe.append(pe)
                full_ae.append(ae)
                good = pe < 0.10 and ae < 5.0
                full_good += good
                c_good += good
                if not good:
                    kind = "twin" if ae > 170.0 and pe < 0.10 else "shift" if pe < 0.10 else "far"
                    fail_kinds[kind] += 1
                if est.has_runner_up:
                    (amb_right if good else amb_wrong).append(est.ambiguity)
            if trk_est is not None:
                trk_all_t.append(trk_est.cpu_time_s)
                if trk_est.source == "track":
                    trk_fast_t.append(trk_est.cpu_time_s)
                if trk_est.ok:
                    trk_ok += 1
                    pe = float(np.linalg.norm(trk_est.t - T_vp.t))
                    ae = angle_deg(trk_est.R, T_vp.R)
                    trk_pe.append(pe)
                    trk_ae.append(ae)
                    if resolved_at is not None:
                        trk_ae_resolved.append(ae)
                    good = pe < 0.10 and ae < 5.0
                    trk_good += good
                    c_tgood += good
            R_ls, t_ls = refine_pose_with_matches(pts, model, ids.tolist(), T_vp.R, T_vp.t)
            ls_pe.append(float(np.linalg.norm(t_ls - T_vp.t)))
            ls_ae.append(angle_deg(R_ls, T_vp.R))
        per_cell.append((cell.key, c_elig, c_good, c_tgood))
        if t_first is not None:
            resolve_s.append(math.inf if resolved_at is None else resolved_at - t_first)
    wall = time.perf_counter() - t_start

    def pct(a, b):
        return 100.0 * a / b if b else float("nan")

    res = {
        "cells": len(cells),
        "frames_per_cell": args.frames,
        "frames": frames_total,
        "eligible_frames": eligible,
        "full": {
            "yield_pct": pct(full_good, eligible),
            "ok_pct": pct(full_ok, eligible),
            "position_m": summary_stats(full_pe),
            "angle_deg": summary_stats(full_ae),
            "time_s": summary_stats(full_t),
        },
        "tracker": {
            "yield_pct": pct(trk_good, eligible),
            "ok_pct": pct(trk_ok, eligible),
            "position_m": summary_stats(trk_pe),
            "angle_deg": summary_stats(trk_ae),
            "time_tracked_s": summary_stats(trk_fast_t),
            "time_all_s": summary_stats(trk_all_t),
            "tracked_pct": pct(len(trk_fast_t), len(trk_all_t)),
        },
        "least_squares_true_matches": {
            "position_m": summary_stats(ls_pe),
            "angle_deg": summary_stats(ls_ae),
        },
        "ambiguity_median": {
            "right": summary_stats(amb_right)["median"],
            "wrong": summary_stats(amb_wrong)["median"],
        },
        "full_misses": fail_kinds,
        "phases_shown": phase_shown,
        "phase_resolved_pct": pct(sum(np.isfinite(resolve_s)), len(resolve_s)),
        "phase_resolve_s": summary_stats([v for v in resolve_s if np.isfinite(v)]),
        "tracker_angle_deg_resolved": summary_stats(trk_ae_resolved),
        "wall_s": wall,
    }

    def line(name, d):
        p, a = d["position_m"], d["angle_deg"]
        print(
            f"  {name:<10} position error mean {100 * p['mean']:.2f} cm, median "
            f"{100 * p['median']:.2f} cm, p95 {100 * p['p95']:.2f} cm | angular error mean "
            f"{a['mean']:.2f} deg, median {a['median']:.2f} deg, p95 {a['p95']:.2f} deg"
        )

    occ = "off" if args.no_occluder else "on (cup + hand)"
    print(
        f"patterntrack bench (simulator): {len(cells)} study cells x {args.frames} frames, "
        f"seed {args.seed}; "
        f"noise {args.pixel_noise:g} px + depth {1e3 * args.depth_noise:g} mm + "
        f"{100 * args.depth_noise_rel:g} % of range; outliers ~{args.outliers:g}/frame; "
        f"occluder {occ}; any roll"
    )
    print(
        f"emitter: phases {args.phases} (frames showing "
        + ", ".join(f"{k}: {v}" for k, v in sorted(phase_shown.items()))
        + f"), geometry {err_struct:g} mrad structured + {err_random:g} mrad random RMS off "
        f"the model; SDK model {model.phase} ({len(model)} dots)"
    )
    print(f"frames with >= {args.min_dots} visible dots: {eligible} of {frames_total}")
    f, t = res["full"], res["tracker"]
    print(
        f"single-frame search: yield {f['yield_pct']:.1f} % (pose within 10 cm and 5 deg), "
        f"pose returned {f['ok_pct']:.1f} %"
    )
    line("(all poses)", f)
    print(
        f"  misses: {fail_kinds['twin']} near-180-deg roll twin, {fail_kinds['shift']} rotated "
        f"(minigrid or row shift), {fail_kinds['far']} over 10 cm, {fail_kinds['none']} no pose"
    )
    print(
        f"  median CPU time per frame {1e3 * f['time_s']['median']:.3f} ms "
        f"(mean {1e3 * f['time_s']['mean']:.3f}, p95 {1e3 * f['time_s']['p95']:.3f})"
    )
    print(f"tracker: yield {t['yield_pct']:.1f} %, pose returned {t['ok_pct']:.1f} %")
    line("(all poses)", t)
    print(
        f"  tracked (fast path) frames {t['tracked_pct']:.1f} %, median CPU time per tracked frame "
        f"{1e3 * t['time_tracked_s']['median']:.3f} ms (p95 "
        f"{1e3 * t['time_tracked_s']['p95']:.3f}); all tracker frames median "
        f"{1e3 * t['time_all_s']['median']:.3f} ms, mean {1e3 * t['time_all_s']['mean']:.3f} ms"
    )
    if lattice_phase.size and len(model.phase_indices) > 1:
        r = res["phase_resolve_s"]
        a = res["tracker_angle_deg_resolved"]
        print(
            f"  absolute phase resolved in {res['phase_resolved_pct']:.0f} % of tracks, "
            f"median {r['median']:.2f} s, p95 {r['p95']:.2f} s after the first frame; "
            f"angular error once resolved mean {a['mean']:.2f} deg, median {a['median']:.2f} deg"
        )
    print("least squares with the true correspondences (reference):")
    line("", res["least_squares_true_matches"])
    print(
        f"ambiguity (runner-up/best) median: right answers {res['ambiguity_median']['right']:.2f}, "
        f"wrong answers {res['ambiguity_median']['wrong']:.2f}"
    )
    if args.per_cell:
        for key, n, g, tg in per_cell:
            print(
                f"  {key:<28} frames {n:4d}  search {pct(g, n):5.1f} %  tracker {pct(tg, n):5.1f} %"
            )
    print(f"wall time {wall:.1f} s")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=1)
    return 0
