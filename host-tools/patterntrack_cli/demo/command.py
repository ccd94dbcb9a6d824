"""`patterntrack demo`: the end-to-end path on the built-in simulator.

The command: its options, the run in order and what it prints. Free-running phones
(the default): tracking phase on emission scenes (free_running), summary, plot,
summary.json. Controlled slots: schedule phase, tracking phase, summary, plot,
summary.json.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
from pathlib import Path

from ..cli import CommandError
from .emission_scene import CAMERAS, ORDERS
from .phases import Demo
from .plot import plot
from .scene import device_name, module_id
from .settings import (
    DATAGRAM_BYTES,
    DEFAULT_SECONDS_MORE,
    DEFAULT_SECONDS_TWO,
    DEVICE_ID_BASE,
    HOST_BACKLOG_S,
    HOST_RCVBUF_BYTES,
    MAX_DEVICES,
    SUPERFRAME_HZ,
    SURFACE,
)
from .summary import (
    bench_figures,
    emitter_model,
    free_running_model,
    lost_in,
    streaming_window,
    summarize,
)

DEFAULT_EMITTERS = "free-running"


def register(sub) -> None:
    p = sub.add_parser(
        "demo",
        help="run the end-to-end demo on the built-in simulator",
        description=__doc__.split("\n\n")[0],
    )
    p.add_argument("--devices", type=int, default=2, help=f"phones on the table (2..{MAX_DEVICES})")
    p.add_argument(
        "--seconds",
        type=float,
        help=f"scene time to track (default {DEFAULT_SECONDS_TWO:g} s for two phones, "
        f"{DEFAULT_SECONDS_MORE:g} s for more)",
    )
    p.add_argument(
        "--emitters",
        choices=("free-running", "controlled-slots"),
        default=DEFAULT_EMITTERS,
        help="free-running: the phones fire on their own clocks and each module's passive "
        "lock steers its camera; controlled-slots: phones fire in host-assigned slots (no "
        f"real phone can); default {DEFAULT_EMITTERS}",
    )
    p.add_argument(
        "--camera",
        choices=sorted(CAMERAS),
        default="imx296",
        help="free-running: the module camera's timing model (default imx296, triggered "
        "global shutter; ov5647: rolling shutter, catches bands of rows)",
    )
    p.add_argument(
        "--phase-timing",
        choices=sorted(ORDERS),
        default="one-phase",
        help="free-running: one phase per 60 Hz cycle (default) or a train of all four",
    )
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--out", default="out/demo", help="output folder (default out/demo)")
    p.add_argument("--firmware", help="patterntrackd binary (default: the release build)")
    p.add_argument(
        "--bench", action="store_true", help="run the modules unpaced: throughput and latency"
    )
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="render processes")
    p.add_argument(
        "--priority",
        action="store_true",
        help="run the modules and the host at raised scheduling priority while tracking "
        "(root only): on a shared machine this approximates hardware, where every module "
        "has its own CPU",
    )
    p.set_defaults(func=run)


def run(args) -> int:
    from .. import modules

    if not 2 <= args.devices <= MAX_DEVICES:
        raise CommandError(f"--devices must be 2..{MAX_DEVICES}, got {args.devices}")
    free = args.emitters == "free-running"
    if args.seconds is None:
        args.seconds = DEFAULT_SECONDS_TWO if args.devices == 2 else DEFAULT_SECONDS_MORE
    if free and args.bench:
        raise CommandError(
            "--bench runs the controlled-slot model: add --emitters controlled-slots"
        )
    if not 0.5 <= args.seconds <= 120:
        raise CommandError(f"--seconds must be 0.5..120, got {args.seconds}")
    firmware = modules.find_firmware(args.firmware)
    if args.priority and os.geteuid() != 0:
        raise CommandError("--priority needs root (it raises scheduling priority)")
    modules.install_signal_handlers()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix="patterntrack-demo-"))
    demo = None
    t0 = time.monotonic()
    try:
        demo = Demo(args, firmware, work)
        print(
            f"PatternTrack demo: {args.devices} simulated phones on a {SURFACE}, each with a "
            f"module running {firmware.name} (UDP to 127.0.0.1:{demo.host.port})"
        )
        if free:
            return _run_free_running(args, demo, out, t0)
        rate = SUPERFRAME_HZ * args.devices * (args.devices - 1)  # dot frames/s, all peers
        held_s = demo.host.receive_buffer / DATAGRAM_BYTES / rate
        if held_s < HOST_BACKLOG_S:
            print(
                f"note: the host's UDP receive buffer ({demo.host.receive_buffer >> 10} KiB, "
                f"net.core.rmem_max) holds about {held_s * 1e3:.0f} ms of dot frames at "
                f"{rate:.0f} frames/s; a receive thread held up longer (a stall of this "
                f"machine) drops frames. `sysctl -w net.core.rmem_max={HOST_RCVBUF_BYTES}` "
                "raises it"
            )
        print(
            f"slot schedule: {args.devices} slots per superframe at {SUPERFRAME_HZ:g} Hz, "
            "cold start"
        )
        sched = demo.schedule_phase()
        s = sched["scheduler"].schedule
        if not sched["scheduler"].converged:
            raise CommandError(
                f"the slot schedule was still colliding after {sched['superframes']} superframes"
            )
        print(
            f"schedule collision-free after {sched['clean_after']} superframe(s) of back-off: "
            + ", ".join(
                f"{device_name(d - DEVICE_ID_BASE)} slot {v}"
                for d, v in sorted(s.assignment.items())
            )
        )
        hist = sched["history"]
        false_alarm = sum(h["truly_collision_free"] and h["captures_flagged"] > 0 for h in hist)
        missed = sum(not h["truly_collision_free"] and h["captures_flagged"] == 0 for h in hist)
        print(
            f"  collision detector against the truth: {missed} colliding superframe(s) missed, "
            f"{false_alarm} clean superframe(s) with a false alarm"
        )
        for i in range(args.devices):
            peers = [device_name(p - DEVICE_ID_BASE) for p in s.peers_seen(module_id(i))]
            print(f"  {device_name(i)}'s module captures {', '.join(peers)}")
        res = demo.track_phase(s, bench=args.bench)
        emitters = emitter_model(s)
        lines, stats, latency = summarize(res, args.devices, emitters)
        print("\n".join(lines))
        # Both phases: the schedule phase's short-lived modules often exit before their
        # ack; the tracking phase's modules get the final schedule when first heard.
        print(
            f"  slot-schedule messages: {demo.schedules_sent} sent (signed), "
            f"{demo.schedules_acked()} acknowledged as applied by the modules"
        )
        missing = [
            f"{device_name(m)}->{device_name(p)}"
            for (m, p), pr in res["pairs"].items()
            if not pr.times
        ]
        seen = "yes" if not missing else "NO, missing " + ", ".join(missing)
        print(f"  each module saw each peer: {seen}")
        bench = None
        real_time = None
        if not args.bench:
            fps = [st["fps"] for st in stats.values()]
            window = streaming_window(res["sequences"])
            real_time = {
                "rendered": res["total"],
                "tracked": res["received"],
                "lost": res["total"] - res["received"],
                "lost_once_all_stream": lost_in(res["sequences"], window) if window else None,
                "dropped_by_host_socket": res["socket_drops"],
                "peer_fps_min": min(fps, default=0.0),
            }
            steady = (
                f", {real_time['lost_once_all_stream']} of them once all {args.devices} stream"
                if window and args.devices > 2
                else ""
            )
            lost = f"{real_time['lost']} lost by modules running behind their camera"
            if res["socket_drops"]:
                lost = (
                    f"{real_time['lost']} lost: {res['socket_drops']} dropped by the host's full "
                    f"receive buffer ({demo.host.receive_buffer >> 10} KiB), "
                    f"{max(0, real_time['lost'] - res['socket_drops'])} by modules running "
                    "behind their camera"
                )
            print(
                f"  real time: {real_time['tracked']} of {real_time['rendered']} dot frames "
                f"tracked ({lost}{steady}), slowest peer {real_time['peer_fps_min']:.1f} of "
                f"{SUPERFRAME_HZ:g} FPS"
            )
        if args.bench:
            bench = bench_figures(res, args.devices)
            print(
                f"  bench: {bench['frames']} dot frames in {bench['span_s']:.2f} s = "
                f"{bench['frames_per_s']:.0f} frames/s through {args.devices} modules and the "
                f"host on this machine; slowest peer {bench['slowest_peer_fps']:.1f} FPS "
                f"(real time needs {SUPERFRAME_HZ:g} per peer, {bench['needed_frames_per_s']:.0f} "
                "frames/s in all)"
            )
            print(
                f"  steady state (all {args.devices} modules streaming, "
                f"{bench['steady_s']:.2f} s): {bench['steady_frames_per_s']:.0f} frames/s, "
                f"slowest peer {bench['steady_slowest_peer_fps']:.1f} FPS"
            )
            print(
                f"  host alone (decode + track, one core): median "
                f"{bench['host_ms_median']:.2f} ms, mean {bench['host_ms_mean']:.2f} ms "
                f"per frame = {bench['host_capacity_per_s']:.0f} frames/s capacity"
            )
            print(
                f"  CPU per dot frame: modules {bench['module_cpu_ms_per_frame']:.2f} ms "
                f"(detect, lift, encode, send), host {bench['host_cpu_ms_per_frame']:.2f} ms "
                f"(receive, decode, track, view): {bench['needed_frames_per_s']:.0f} frames/s "
                f"take {bench['cores_needed']:.2f} cores (this machine has {os.cpu_count()}, "
                f"shared; load average {os.getloadavg()[0]:.1f})"
            )
        png = out / "demo.png"
        plot(res, args.seed, args.devices, png)
        summary = {
            "devices": args.devices,
            "seed": args.seed,
            "seconds": args.seconds,
            **emitters,
            "schedule": {
                "superframes_until_clean": sched["clean_after"],
                "history": sched["history"],
                "final": {device_name(d - DEVICE_ID_BASE): v for d, v in s.assignment.items()},
            },
            "pairs": stats,
            "latency_ms": latency,
            "bench": bench,
            "real_time": real_time,
            "source": "simulator",
        }
        (out / "summary.json").write_text(json.dumps(summary, indent=1))
        print(f"wrote {png} and {out / 'summary.json'} ({time.monotonic() - t0:.0f} s in total)")
        return 0
    finally:
        modules.stop_all()
        if demo is not None:
            demo.host.close()
        shutil.rmtree(work, ignore_errors=True)


def describe_identity(track: dict) -> str:
    """Which phone the host named an emitter track, graded against the truth."""
    truth = max(track["truth"], key=track["truth"].get)
    if track["named"] is None:
        # No reason: the identifier could tell only after the track's last pose.
        why = track["identifier"]["reason"] or "told only after its last pose"
        return f"not named yet: {why} ({track['poses']} poses; it is {truth})"
    verdict = "right" if track["named"] == truth else f"WRONG, it is {truth}"
    return (
        f"named {track['named']} ({verdict}) {track['named_after_s']:.1f} s after its first "
        f"pose; {track['named_wrong']} of {track['named_poses']} named poses wrong"
    )


def _run_free_running(args, demo: Demo, out: Path, t0: float) -> int:
    """The default run: free-running phones, the modules' passive locks, summary."""
    from .free_running import track_free_running

    print(
        f"emitters: free-running ({args.phase_timing} phase timing), module camera "
        f"{args.camera}; each module locks on by itself"
    )
    res = track_free_running(demo, args.camera, args.phase_timing)
    emitters = free_running_model(res, args.camera, args.phase_timing)
    lines, stats, latency = summarize(res, args.devices, emitters)
    print("\n".join(lines))
    modules_fr = res["free_running"]["modules"]
    for name, st in modules_fr.items():
        lock = "never" if st["lock_s"] is None else f"{st['lock_s']:.2f} s"
        print(
            f"  {name}'s module: locked after {lock} ({st['locked_frames']} of "
            f"{st['frames']} frames locked), a pose on {100 * st['posed_share']:.1f} % of "
            f"its frames, {100 * st['posed_share_after_lock']:.1f} % once locked "
            f"({st['timed_frames']} with the timing label)"
        )
        for track, tr in st["emitter_tracks"].items():
            print(f"    emitter track {track}: {describe_identity(tr)}")
    png = out / "demo.png"
    plot(res, args.seed, args.devices, png)
    summary = {
        "devices": args.devices,
        "seed": args.seed,
        "seconds": args.seconds,
        **emitters,
        "modules": modules_fr,
        "pairs": stats,
        "latency_ms": latency,
        "bench": None,
        "real_time": {
            "tracked": res["received"],
            "dropped_by_host_socket": res["socket_drops"],
        },
        "source": "simulator",
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    print(f"wrote {png} and {out / 'summary.json'} ({time.monotonic() - t0:.0f} s in total)")
    return 0
