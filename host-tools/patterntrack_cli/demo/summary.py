"""The summary of a run: the emitter model simulated, per pair and overall errors, latency,
real time and bench figures."""

from __future__ import annotations

import math

import numpy as np

from .scene import device_name
from .settings import SUPERFRAME_HZ


def emitter_model(schedule) -> dict:
    """The emitter timing the run simulated (summary.json's "emitters" and
    "emitter_timing"). The demo's phones fire in the slots the host assigns them
    ("controlled-slots"), which no phone can do today: real emitters free-run on their
    own clocks (firmware ``lock.emitters = "free-running"``, docs/emitter-lock.md)."""
    from patterntrack.sim.render import Emitter

    return {
        "emitters": "controlled-slots",
        "emitter_timing": {
            "superframe_hz": SUPERFRAME_HZ,
            "slots_per_superframe": int(schedule.n_slots),
            "slot_ms": float(schedule.slot_s * 1e3),
            "pulse_ms": float(Emitter().pulse_s * 1e3),  # each emission, inside its slot
        },
    }


def free_running_model(result: dict, camera: str, order: str) -> dict:
    """The free-running emitter timing a run simulated (summary.json's "emitters" and
    "emitter_timing"): per phone its period, clock offset and drift against the module
    clocks, the phase timing hypothesis, and the module camera's timing model."""
    from . import emission_scene as es
    from . import phone_apps

    phones = result["free_running"]["phones"]
    return {
        "emitters": "free-running",
        "emitter_timing": {
            "phones": {
                device_name(e.phone): {
                    "period_ms": 1e3 / (e.cycle_hz * (1 + e.clock_offset_ppm * 1e-6)),
                    "clock_offset_ppm": e.clock_offset_ppm,
                    "drift_ppm_per_min": e.drift_ppm_per_min,
                    "first_pulse_s": e.first_cycle_s,
                    "phase_order": list(e.phase_order),
                }
                for e in phones
            },
            "phase_timing": es.ORDERS[order],
            "cycle_hz": phones[0].cycle_hz,
            "pulse_us": es.PULSE_US,
            "train_spacing_us": es.TRAIN_SPACING_US if order == "train" else None,
            "camera": es.CAMERAS[camera][0],
            "exposure_us": es.EXPOSURE_US,
            "frame_us": es.FRAME_US,
            "scene_step_hz": es.STEP_HZ,
            # The host names emitter tracks from the phones' own AR streams (phone_apps:
            # simulated, with their AR worlds, drift and jitter); the truth only grades.
            "peer_identity": "motion consistency with each phone's AR stream",
            "phone_stream": {
                "rate_hz": es.STEP_HZ,
                "jitter_mm": 1e3 * phone_apps.JITTER_M,
                "jitter_deg": math.degrees(phone_apps.JITTER_RAD),
                "drift_mm_per_s": 1e3 * phone_apps.DRIFT_M_PER_S,
            },
        },
    }


def describe_emitters(model: dict) -> str:
    """One summary line naming the emitter model of `model` (from emitter_model or
    free_running_model)."""
    t = model["emitter_timing"]
    if model["emitters"] == "free-running":
        ppm = ", ".join(f"{v['clock_offset_ppm']:+.0f}" for v in t["phones"].values())
        return (
            f"  emitters: free-running at {t['cycle_hz']:g} Hz on the phones' own clocks "
            f"({ppm} ppm), {t['phase_timing']}, {t['pulse_us']:g} us pulses; camera "
            f"{t['camera']}, {t['exposure_us']:g} us exposures steered by the module's "
            "passive lock; peers named by matching each phone's own AR motion"
        )
    return (
        f"  emitters: {model['emitters']} (each phone fires a {t['pulse_ms']:g} ms pulse in "
        f"its own {t['slot_ms']:.2f} ms slot, {t['slots_per_superframe']} slots per "
        f"{t['superframe_hz']:g} Hz superframe; real phones free-run)"
    )


def summarize(result: dict, n: int, emitters: dict) -> tuple[list[str], dict, dict | None]:
    """Summary lines, per-pair figures and latency of a run; emitters: emitter_model()."""
    pairs = result["pairs"]
    lines = ["", "Summary (simulated scene; figures from the simulator, not hardware):"]
    lines.append(describe_emitters(emitters))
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
            "pos_cm_median": float(np.median(pe[ok]) * 100) if ok.any() else None,
            "ang_deg_median": float(np.degrees(np.median(ae[ok]))) if ok.any() else None,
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
