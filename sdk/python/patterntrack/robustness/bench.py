"""The robustness bench: the pose SDK on independently drawn scenes.

Single frames: `frames` scenes, one frame each, the full search
(`estimate_pose`). Tracked: `sequences` hand-held sequences of `sequence_frames`
frames at 30 FPS (projector 0.2 m/s and 20 deg/s mean, viewer a quarter of
that, both with tremor) through one `Tracker` each. Frames with at least
`min_dots` pattern dots count. A pose is right within 10 cm and 5 deg of the
truth; `ok` but not right is wrong. Errors (mean, median) are over right poses;
times are the solver's CPU time on the calling thread. Frames without a pose
include the ambiguous ones (ok False, `ambiguous` True: the pose is a guess the
frame cannot confirm); how often that guess is right is printed too. Ambiguity is
checked against its contract: among ok frames with ambiguity < 0.5, the share
wrong.
"""

from __future__ import annotations

import math
import time

import numpy as np

from .motion import HandHeld
from .observe import observe
from .scene import draw_scene
from .seeds import check_seed

RIGHT_POSITION_M = 0.10
RIGHT_ANGLE_DEG = 5.0
FPS = 30.0


def angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """Angle between two rotations, degrees."""
    c = (np.trace(Ra.T @ Rb) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


def summary_stats(values) -> dict:
    """Count, mean, median and 95th percentile (NaN when empty)."""
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        return {"n": 0, "mean": float("nan"), "median": float("nan"), "p95": float("nan")}
    return {
        "n": int(v.size),
        "mean": float(v.mean()),
        "median": float(np.median(v)),
        "p95": float(np.percentile(v, 95)),
    }


class _Tally:
    """Right / wrong / no pose counts, errors of right poses, ambiguity contract."""

    def __init__(self) -> None:
        self.frames = self.right = self.wrong = self.none = 0
        self.ambiguous = self.ambiguous_right = 0  # not ok for ambiguity; its guess right
        self.pos, self.ang, self.times = [], [], []
        self.low_amb = self.low_amb_wrong = 0
        self.wrong_kinds = {"twin": 0, "rotated": 0, "far": 0}
        self.by_layout: dict[str, list[int]] = {}
        self.small = [0, 0]  # frames with < 40 dots: count, right

    def add(self, est, frame, layout: str) -> None:
        self.frames += 1
        lay = self.by_layout.setdefault(layout, [0, 0])
        lay[0] += 1
        small = frame.dots < 40
        self.small[0] += small
        self.times.append(est.cpu_time_s)
        pe = float(np.linalg.norm(est.t - frame.t_viewer_projector))
        ae = angle_deg(est.R, frame.R_viewer_projector)
        right = pe < RIGHT_POSITION_M and ae < RIGHT_ANGLE_DEG
        if not est.ok:
            self.none += 1
            if est.ambiguous:
                self.ambiguous += 1
                self.ambiguous_right += right
            return
        if est.ambiguity < 0.5:
            self.low_amb += 1
            self.low_amb_wrong += not right
        if right:
            self.right += 1
            lay[1] += 1
            self.small[1] += small
            self.pos.append(pe)
            self.ang.append(ae)
        else:
            self.wrong += 1
            kind = "twin" if ae > 170.0 else "rotated" if pe < RIGHT_POSITION_M else "far"
            self.wrong_kinds[kind] += 1

    def figures(self) -> dict:
        def pct(a, b):
            return 100.0 * a / b if b else float("nan")

        return {
            "frames": self.frames,
            "right_pct": pct(self.right, self.frames),
            "wrong_pct": pct(self.wrong, self.frames),
            "no_pose_pct": pct(self.none, self.frames),
            "ambiguous_pct": pct(self.ambiguous, self.frames),
            "ambiguous_guess_right_pct": pct(self.ambiguous_right, self.ambiguous),
            "wrong_kinds": self.wrong_kinds,
            "position_m": summary_stats(self.pos),
            "angle_deg": summary_stats(self.ang),
            "time_s": summary_stats(self.times),
            "ambiguity_below_half": {
                "frames": self.low_amb,
                "wrong_pct": pct(self.low_amb_wrong, self.low_amb),
            },
            "frames_under_40_dots": {
                "share_pct": pct(self.small[0], self.frames),
                "right_pct": pct(self.small[1], self.small[0]),
            },
            "right_pct_by_layout": {k: pct(v[1], v[0]) for k, v in sorted(self.by_layout.items())},
        }


def single_frames(model, seed: int, report: bool, frames: int, min_dots: int, options=None):
    """Yields (frame, layout name) for `frames` independent scenes."""
    import patterntrack as pt

    check_seed(seed, report)
    rays = model.rays
    for k in range(frames):
        rng = np.random.default_rng([seed, 0, k])
        sc = draw_scene(rng, len(rays))
        fr = observe(
            sc,
            rays,
            sc.R_world_viewer,
            sc.t_world_viewer,
            sc.R_world_projector,
            sc.t_world_projector,
            rng,
            {},
        )
        if fr.dots < min_dots:
            continue
        yield fr, sc.layout.name, pt.estimate_pose(fr.points, model, options)


def tracked_sequence(model, seed: int, report: bool, index: int, n_frames: int):
    """Yields (frame, time) of hand-held sequence `index`."""
    check_seed(seed, report)
    rays = model.rays
    rng = np.random.default_rng([seed, 1, index])
    sc = draw_scene(rng, len(rays))
    duration = n_frames / FPS
    proj = HandHeld(
        rng,
        sc.R_world_projector,
        sc.t_world_projector,
        duration,
        rng.uniform(0.15, 0.25),
        np.radians(rng.uniform(15.0, 25.0)),
    )
    view = HandHeld(rng, sc.R_world_viewer, sc.t_world_viewer, duration, 0.05, np.radians(5.0))
    edge_state: dict = {}
    for i in range(n_frames):
        t = i / FPS
        R_wp, t_wp = proj.pose(t)
        R_wv, t_wv = view.pose(t)
        yield sc.layout.name, observe(sc, rays, R_wv, t_wv, R_wp, t_wp, rng, edge_state), t


def run_bench(
    model,
    seed: int,
    report: bool = False,
    frames: int = 600,
    sequences: int = 20,
    sequence_frames: int = 60,
    min_dots: int = 12,
    options: dict | None = None,
) -> dict:
    """Both runs; returns the figures (see the module docstring). A reporting run
    (report=True) takes a reserved seed and no option overrides."""
    import patterntrack as pt

    check_seed(seed, report)
    if report and options:
        raise ValueError("a reporting run measures the shipped defaults: no option overrides")
    t0 = time.perf_counter()
    one = _Tally()
    for fr, layout, est in single_frames(model, seed, report, frames, min_dots, options):
        one.add(est, fr, layout)
    trk = _Tally()
    tracked_t = []
    for s in range(sequences):
        tracker = pt.Tracker(model, options)
        for layout, fr, t in tracked_sequence(model, seed, report, s, sequence_frames):
            est = tracker.update(fr.points, t) if len(fr.points) else None
            if fr.dots < min_dots or est is None:
                continue
            trk.add(est, fr, layout)
            if est.source == "track":
                tracked_t.append(est.cpu_time_s)
    res = {
        "seed": seed,
        "report": report,
        "single_frame": one.figures(),
        "tracked": trk.figures(),
        "wall_s": time.perf_counter() - t0,
    }
    res["tracked"]["fast_path_time_s"] = summary_stats(tracked_t)
    res["tracked"]["fast_path_pct"] = 100.0 * len(tracked_t) / max(1, trk.frames)
    return res


def print_figures(res: dict, out=print) -> None:
    def block(name, f):
        p, a, t = f["position_m"], f["angle_deg"], f["time_s"]
        k = f["wrong_kinds"]
        amb = f["ambiguity_below_half"]
        out(
            f"{name}: {f['frames']} frames: right {f['right_pct']:.1f} %, ok but wrong "
            f"{f['wrong_pct']:.2f} % ({k['twin']} roll twin, {k['rotated']} rotated, {k['far']} "
            f"far), no pose {f['no_pose_pct']:.1f} % (of which ambiguous "
            f"{f['ambiguous_pct']:.1f} %, its guess right {f['ambiguous_guess_right_pct']:.0f} %)"
        )
        out(
            f"  right poses: position mean {100 * p['mean']:.2f} cm, median "
            f"{100 * p['median']:.2f} cm | angle mean {a['mean']:.2f} deg, median "
            f"{a['median']:.2f} deg"
        )
        out(
            f"  CPU time per frame median {1e3 * t['median']:.3f} ms, p95 {1e3 * t['p95']:.3f} ms,"
            f" mean {1e3 * t['mean']:.3f} ms"
        )
        out(
            f"  ambiguity < 0.5: {amb['frames']} frames, {amb['wrong_pct']:.2f} % wrong; frames "
            f"under 40 dots {f['frames_under_40_dots']['share_pct']:.1f} % (right "
            f"{f['frames_under_40_dots']['right_pct']:.1f} %)"
        )
        out(
            "  right by layout: "
            + ", ".join(f"{k} {v:.1f} %" for k, v in f["right_pct_by_layout"].items())
        )

    kind = "reporting" if res["report"] else "tuning"
    out(f"independent bench ({kind} seed {res['seed']}; simulated scenes, not the study grid)")
    block("single frame (full search)", res["single_frame"])
    block("tracked (hand-held, 30 FPS)", res["tracked"])
    fp = res["tracked"]["fast_path_time_s"]
    out(
        f"  tracked fast path {res['tracked']['fast_path_pct']:.1f} % of frames, CPU time median "
        f"{1e3 * fp['median']:.3f} ms, p95 {1e3 * fp['p95']:.3f} ms"
    )
    out(f"wall time {res['wall_s']:.1f} s")
