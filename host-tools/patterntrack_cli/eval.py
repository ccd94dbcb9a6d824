"""`patterntrack eval`: the paper's user study, reproduced in simulation.

Grid (patterntrack.sim.study): six surfaces x three viewing angles x three viewing
distances; a static viewer module, a hand-held projector 0.5-1.5 m from the
surface in a serpentine orbit, 30 FPS sessions. Every frame goes through the full
pipeline: the simulator renders the IR frame (and the viewer phone's surface) into
a capture folder, the real module firmware (patterntrackd: detector + lifter)
reads it and writes its dot frames (jsonl link), and the SDK's tracker estimates
the projector's 6-DOF pose, which is compared with the simulator's truth.

Per cell and overall: mean and SD of position error (cm) and angular error (deg)
over the frames with an estimate, the share of frames with the pattern detected
(the detector found at least DETECTED_MIN_DOTS dots of it) and the share with a
6-DOF estimate. Written to the output folder: table.md (markdown, with the paper's
published row beside ours), results.json, frames.csv and the plots
error_by_condition.png and error_vs_projector_distance.png.
"""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .cli import CommandError
from .progress import map_with_progress, worker_step

# A frame counts as "pattern detected" when the detector found this many dots that
# the truth says belong to the peer's pattern (a unit square has 4; 6 leaves room).
DETECTED_MIN_DOTS = 6
# A detected dot belongs to the pattern when it lies this close to a true dot, pixels.
MATCH_RADIUS_PX = 2.0

# The paper's published figures (PatternTrack, CHI '25; real captures, 6 surfaces x
# 3 angles x 3 distances): mean position and angular error, share of frames with
# the pattern detected (about 85 % overall, 57 % on the concrete sidewalk).
PAPER = {"pos_cm": 11.02, "ang_deg": 6.81, "detected": 0.85, "detected_concrete": 0.57}

# Error fields of a FrameRecord: name, scale to the plotted unit, axis label.
_ERRORS = (
    ("pos_err_m", 100.0, "position error (cm)"),
    ("ang_err_rad", 180 / math.pi, "angular error (deg)"),
)

QUICK = {"frames": 24, "cells": "quick"}  # one cell per surface, 24 frames each
FULL_FRAMES = 150  # 5 s at 30 FPS per cell


@dataclass
class FrameRecord:
    """One frame's outcome (errors NaN when there was no estimate)."""

    cell: str
    surface: str
    angle: str
    distance: float
    frame: int
    n_truth: int  # dots of the peer's pattern in the image (simulator truth)
    n_found: int  # dots the detector reported
    n_matched: int  # of those, on a true dot
    detected: bool
    estimated: bool
    pos_err_m: float
    ang_err_rad: float
    projector_distance_m: float  # projector to the surface along the normal
    projector_range_m: float  # projector to viewer


# ---------------------------------------------------------------------------
# Cells


def select_cells(spec: str):
    """Cells for `--cells`: 'all', 'quick' (one per surface at 1.0 m, middle angle),
    or a comma list of 'surface:angle:distance' keys where any part may be '*'."""
    from patterntrack.sim import study

    cells = study.study_cells()
    if spec == "all":
        return cells
    if spec == "quick":
        out = []
        for s in study.SURFACES:
            kind = "wall" if s in study.WALL_SURFACES else "horizontal"
            out.append(study.StudyCell(s, study.ANGLES[kind][1], 1.0))
        return out
    chosen = []
    for part in spec.split(","):
        bits = part.strip().split(":")
        if len(bits) != 3:
            raise CommandError(f"--cells: {part!r} is not 'surface:angle:distance' (or 'all')")
        hit = [
            c
            for c in cells
            if (bits[0] in ("*", c.surface))
            and (bits[1] in ("*", c.angle))
            and (bits[2] == "*" or _same_distance(bits[2], c.distance))
        ]
        if not hit:
            raise CommandError(f"--cells: {part!r} matches no study cell")
        chosen.extend(c for c in hit if c not in chosen)
    return chosen


def _same_distance(text: str, d: float) -> bool:
    try:
        return abs(float(text) - d) < 1e-9
    except ValueError:
        raise CommandError(f"--cells: distance {text!r} is not a number") from None


# ---------------------------------------------------------------------------
# The per-cell pipeline (runs in a worker process)


def rotation_angle(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Angle of the rotation between R_a and R_b, radians."""
    c = (np.trace(R_a.T @ R_b) - 1.0) / 2.0
    return float(math.acos(min(1.0, max(-1.0, c))))


def read_dot_frames(path: Path) -> list[dict]:
    """The dot_frame objects of a patterntrackd jsonl file, in order."""
    out = []
    with open(path) as f:
        for n, line in enumerate(f, 1):
            line = line.strip()
            if not line:
                continue
            try:
                obj = json.loads(line)
            except json.JSONDecodeError as e:
                raise CommandError(f"{path}:{n}: not JSON ({e})") from None
            if obj.get("type") == "dot_frame":
                out.append(obj)
    return out


def frame_points(obj: dict) -> tuple[np.ndarray, np.ndarray]:
    """(pixels (N, 2), lifted points (M, 3)) of one jsonl dot frame."""
    dots = obj.get("dots", [])
    uv = np.array([[d["u"], d["v"]] for d in dots], dtype=np.float64).reshape(-1, 2)
    pts = np.array([d["point"] for d in dots if d.get("point") is not None], dtype=np.float64)
    return uv, pts.reshape(-1, 3)


def _match_count(found: np.ndarray, truth: np.ndarray) -> int:
    if len(found) == 0 or len(truth) == 0:
        return 0
    d = np.linalg.norm(found[:, None, :] - truth[None, :, :], axis=2)
    return int(np.count_nonzero(d.min(axis=1) <= MATCH_RADIUS_PX))


def simulate_cell(cell, seed: int, n_frames: int, folder: Path) -> None:
    """Render one study session into a capture folder (truth in frames/N.json)."""
    from patterntrack.sim import scenes

    scenes.write_simulation(folder, f"study:{cell.key}", n_frames, seed)


def track_cell(cell, folder: Path, dot_frames: list[dict]) -> list[FrameRecord]:
    """Run the SDK tracker over a cell's dot frames and score it against truth."""
    import patterntrack as pt
    from patterntrack.capture import Capture, truth_peers

    model = pt.PatternModel.builtin("iphone-lidar")
    # The simulated emitter shows the model's default phase (sim/scenes.py).
    model = model.select(model.default_phase)
    tracker = pt.Tracker(model)
    cap = Capture(folder)
    frames = list(cap)
    if len(dot_frames) != len(frames):
        raise CommandError(
            f"{cell.key}: the firmware sent {len(dot_frames)} dot frames for {len(frames)} images"
        )
    out = []
    for fr, obj in zip(frames, dot_frames):
        meta = fr.meta or {}
        peers = [p for p in truth_peers(meta) if p.role == "peer"]
        peer = peers[0] if peers else None
        uv, pts = frame_points(obj)
        t_s = meta.get("timestamp_s", fr.index / 30.0)
        est = tracker.update(pts, float(t_s)) if len(pts) else None
        n_truth = len(peer.ids) if peer else 0
        n_matched = _match_count(uv, peer.centroids) if peer else 0
        pos = ang = math.nan
        estimated = bool(est is not None and est.ok)
        if estimated and peer is not None:
            pos = float(np.linalg.norm(np.asarray(est.t) - peer.t))
            ang = rotation_angle(np.asarray(est.R), peer.R)
        plane = meta.get("truth", {}).get("plane")
        proj_dist = proj_range = math.nan
        if peer is not None:
            proj_range = float(np.linalg.norm(peer.t))
            if plane:
                n = np.asarray(plane["n"], dtype=np.float64)
                proj_dist = float(abs(n @ peer.t - plane["d"]))
        out.append(
            FrameRecord(
                cell=cell.key,
                surface=cell.surface,
                angle=cell.angle,
                distance=cell.distance,
                frame=fr.index,
                n_truth=n_truth,
                n_found=len(uv),
                n_matched=n_matched,
                detected=n_matched >= DETECTED_MIN_DOTS,
                estimated=estimated,
                pos_err_m=pos,
                ang_err_rad=ang,
                projector_distance_m=proj_dist,
                projector_range_m=proj_range,
            )
        )
    return out


def _init_worker() -> None:
    from . import modules

    modules.install_signal_handlers()  # a terminated worker stops its patterntrackd too


def run_cell(job: dict) -> list[dict]:
    """Worker: simulate, run the firmware, track, score. Steps: 3 per cell."""
    from patterntrack.sim.study import StudyCell

    from . import modules

    cell = StudyCell.parse(job["cell"])
    folder = Path(job["workdir"]) / cell.key.replace(":", "_")
    simulate_cell(cell, job["seed"], job["frames"], folder)
    worker_step()
    jsonl = folder / "dots.jsonl"
    cfg = modules.write_config(folder / "patterntrackd.json")
    modules.run(
        [
            job["firmware"],
            "--source",
            f"file:{folder}",
            "--link",
            f"jsonl:{jsonl}",
            "--config",
            str(cfg),
        ],
        timeout_s=120 + job["frames"],
        log_path=folder / "patterntrackd.log",
    )
    worker_step()
    recs = track_cell(cell, folder, read_dot_frames(jsonl))
    worker_step()
    if not job["keep"]:
        shutil.rmtree(folder, ignore_errors=True)
    return [asdict(r) for r in recs]


# ---------------------------------------------------------------------------
# Aggregation, table, plots


def summarize(records: list[dict]) -> dict:
    """Mean/SD of errors over frames with an estimate, shares over all frames."""
    n = len(records)
    est = [r for r in records if r["estimated"]]
    pos = np.array([r["pos_err_m"] for r in est], dtype=np.float64) * 100.0
    ang = np.degrees(np.array([r["ang_err_rad"] for r in est], dtype=np.float64))

    def stat(a, f):
        return float(f(a)) if len(a) else math.nan

    return {
        "frames": n,
        "detected": sum(r["detected"] for r in records) / n if n else math.nan,
        "estimated": len(est) / n if n else math.nan,
        "pos_cm_mean": stat(pos, np.mean),
        "pos_cm_sd": stat(pos, np.std),
        "pos_cm_median": stat(pos, np.median),
        "ang_deg_mean": stat(ang, np.mean),
        "ang_deg_sd": stat(ang, np.std),
        "ang_deg_median": stat(ang, np.median),
        # estimates that took the pattern's near-180-degree roll twin (docs/pattern.md)
        "roll_twin": float(np.mean(ang > 90.0)) if len(ang) else math.nan,
    }


def group(records: list[dict], key: str) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for r in records:
        out.setdefault(str(r[key]), []).append(r)
    return out


def _pct(x: float) -> str:
    return "-" if not math.isfinite(x) else f"{100 * x:.1f} %"


def _ms(mean: float, sd: float, digits: int = 2) -> str:
    if not math.isfinite(mean):
        return "-"
    return f"{mean:.{digits}f} ± {sd:.{digits}f}"


def _row(label: str, s: dict) -> str:
    return (
        f"| {label} | {s['frames']} | {_pct(s['detected'])} | {_pct(s['estimated'])} | "
        f"{_ms(s['pos_cm_mean'], s['pos_cm_sd'])} | {_ms(s['ang_deg_mean'], s['ang_deg_sd'])} | "
        f"{_med(s)} | {_pct(s['roll_twin'])} |"
    )


def _med(s: dict) -> str:
    if not math.isfinite(s["pos_cm_median"]):
        return "-"
    return f"{s['pos_cm_median']:.2f} cm, {s['ang_deg_median']:.2f} deg"


def markdown_table(records: list[dict], cells, meta: dict) -> str:
    """The study table: ours overall beside the paper's, then per surface and per cell."""
    head = (
        "| | frames | pattern detected | 6-DOF estimate | position error (cm) | "
        "angular error (deg) | median errors | roll twin |\n"
        "|---|---:|---:|---:|---:|---:|---:|---:|"
    )
    overall = summarize(records)
    lines = [
        f"Simulated study ({meta['cells']} cells x {meta['frames']} frames at 30 FPS, "
        f"seed {meta['seed']}). All figures below come from the simulator, not from "
        "real captures; the paper's row is its published result on real captures.",
        "",
        head,
        "| Paper (real captures, CHI '25) | - | ~85 % (57 % on concrete) | - | 11.02 | 6.81 "
        "| - | - |",
        _row("**PatternTrack, simulated (all cells)**", overall),
        "",
        "Mean ± SD (and median) over the frames with an estimate; shares over all frames. "
        "*Roll twin*: share of estimates with an angular error above 90 deg, i.e. the "
        "pattern's near-180-degree roll twin (docs/pattern.md) was taken for the pose.",
        "",
        "By surface:",
        "",
        head,
    ]
    for surface, recs in group(records, "surface").items():
        lines.append(_row(surface, summarize(recs)))
    for key, title in (("angle", "viewing angle"), ("distance", "viewing distance (m)")):
        lines += ["", f"By {title}:", "", head]
        for value, recs in sorted(group(records, key).items(), key=lambda kv: _sort_key(kv[0])):
            lines.append(_row(value, summarize(recs)))
    lines += ["", "Per cell:", "", head]
    by_cell = group(records, "cell")
    for c in cells:
        if c.key in by_cell:
            lines.append(_row(c.key, summarize(by_cell[c.key])))
    return "\n".join(lines) + "\n"


def _sort_key(v: str):
    try:
        return (0, float(v), v)
    except ValueError:
        return (1, 0.0, v)


def plots(records: list[dict], out: Path) -> list[Path]:
    """Plots shaped like the paper's: error by surface, angle, distance; error vs
    projector distance. Returns the files written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    est = [r for r in records if r["estimated"] and math.isfinite(r["pos_err_m"])]
    files = []
    fig, axes = plt.subplots(2, 3, figsize=(14, 7.5), constrained_layout=True)
    for col, (key, title) in enumerate(
        (("surface", "surface"), ("angle", "viewing angle"), ("distance", "viewing distance (m)"))
    ):
        groups = sorted(group(est, key).items(), key=lambda kv: _sort_key(kv[0]))
        if key == "surface":
            groups = list(group(est, key).items())
        labels = [g for g, _ in groups]
        for row, (field, scale, unit) in enumerate(
            (
                ("pos_err_m", 100.0, "position error (cm)"),
                ("ang_err_rad", 180 / math.pi, "angular error (deg)"),
            )
        ):
            ax = axes[row, col]
            data = [np.array([r[field] for r in recs]) * scale for _, recs in groups]
            if data:
                ax.boxplot(data, showfliers=False)
                ax.scatter(
                    range(1, len(data) + 1),
                    [d.mean() for d in data],
                    marker="D",
                    color="tab:red",
                    zorder=3,
                    label="mean",
                )
                ax.set_xticks(range(1, len(labels) + 1), labels, rotation=30, ha="right")
            ax.set_ylabel(unit)
            ax.set_title(f"by {title}")
            ax.grid(axis="y", alpha=0.3)
    axes[0, 0].legend(loc="upper left")
    fig.suptitle("PatternTrack simulated study: error by condition (simulator, not real captures)")
    p = out / "error_by_condition.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    files.append(p)

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5), constrained_layout=True)
    dist = np.array([r["projector_distance_m"] for r in est])
    for ax, (field, scale, unit) in zip(
        axes,
        (
            ("pos_err_m", 100.0, "position error (cm)"),
            ("ang_err_rad", 180 / math.pi, "angular error (deg)"),
        ),
    ):
        err = np.array([r[field] for r in est]) * scale
        ok = np.isfinite(dist) & np.isfinite(err)
        ax.scatter(dist[ok], err[ok], s=4, alpha=0.25, label="frames")
        edges = np.linspace(0.4, 1.6, 13)
        centres, means = [], []
        for lo, hi in zip(edges[:-1], edges[1:]):
            m = ok & (dist >= lo) & (dist < hi)
            if m.sum() >= 3:
                centres.append((lo + hi) / 2)
                means.append(err[m].mean())
        ax.plot(centres, means, "o-", color="tab:red", label="mean per 10 cm")
        ax.set_xlabel("projector distance to the surface (m)")
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3)
        ax.legend()
    fig.suptitle("Error against projector distance (simulator)")
    p = out / "error_vs_projector_distance.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    files.append(p)
    return files


def write_outputs(records: list[dict], cells, meta: dict, out: Path) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "frames.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(FrameRecord.__dataclass_fields__))
        w.writeheader()
        w.writerows(records)
    results = {
        "meta": meta,
        "paper": PAPER,
        "overall": summarize(records),
        "by_surface": {k: summarize(v) for k, v in group(records, "surface").items()},
        "by_angle": {k: summarize(v) for k, v in group(records, "angle").items()},
        "by_distance": {k: summarize(v) for k, v in group(records, "distance").items()},
        "by_cell": {k: summarize(v) for k, v in group(records, "cell").items()},
    }
    (out / "results.json").write_text(json.dumps(results, indent=1, allow_nan=True))
    (out / "table.md").write_text(markdown_table(records, cells, meta))
    plots(records, out)
    return results


# ---------------------------------------------------------------------------
# Command


def register(sub) -> None:
    p = sub.add_parser(
        "eval",
        help="reproduce the paper's study in simulation (table + plots)",
        description=__doc__.split("\n\n")[0],
    )
    p.add_argument("--quick", action="store_true", help="small size for CI (one cell per surface)")
    p.add_argument("--frames", type=int, help=f"frames per cell (default {FULL_FRAMES})")
    p.add_argument("--cells", help="'all' (default), 'quick' or keys like 'gray-table:*:1.0'")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="worker processes")
    p.add_argument("--out", default="out/eval", help="output folder (default out/eval)")
    p.add_argument("--firmware", help="patterntrackd binary (default: the release build)")
    p.add_argument("--keep", action="store_true", help="keep the rendered capture folders")
    p.set_defaults(func=run)


def run(args) -> int:
    from . import modules

    firmware = modules.find_firmware(args.firmware)
    n_frames = args.frames or (QUICK["frames"] if args.quick else FULL_FRAMES)
    if n_frames < 1:
        raise CommandError(f"--frames must be at least 1, got {n_frames}")
    if args.jobs < 1:
        raise CommandError(f"--jobs must be at least 1, got {args.jobs}")
    cells = select_cells(args.cells or (QUICK["cells"] if args.quick else "all"))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix="eval-", dir=out)) if args.keep else None
    tmp = tempfile.TemporaryDirectory(prefix="patterntrack-eval-") if work is None else None
    workdir = work or Path(tmp.name)
    jobs = [
        {
            "cell": c.key,
            "seed": args.seed,
            "frames": n_frames,
            "firmware": str(firmware),
            "workdir": str(workdir),
            "keep": args.keep,
        }
        for c in cells
    ]
    print(
        f"patterntrack eval: {len(cells)} cells x {n_frames} frames, {args.jobs} workers, "
        f"firmware {firmware}",
        flush=True,
    )
    t0 = time.monotonic()
    records = _run_jobs(jobs, args.jobs)
    took = time.monotonic() - t0
    meta = {
        "cells": len(cells),
        "frames": n_frames,
        "seed": args.seed,
        "seconds": round(took, 1),
        "source": "simulator",
    }
    results = write_outputs(records, cells, meta, out)
    if tmp is not None:
        tmp.cleanup()
    o = results["overall"]
    print(_row("simulated, all cells", o).replace("|", " ").strip())
    print(f"\nwrote {out}/table.md, results.json, frames.csv and plots in {took:.1f} s")
    print((out / "table.md").read_text().split("\n\nBy surface")[0])
    return 0


def _run_jobs(jobs: list[dict], n_workers: int) -> list[dict]:
    """Run the cells over a process pool with a progress bar on stderr."""
    per_cell = map_with_progress(run_cell, jobs, n_workers, 3 * len(jobs), "eval", _init_worker)
    return [r for recs in per_cell for r in recs]
