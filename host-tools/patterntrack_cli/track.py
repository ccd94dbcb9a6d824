"""`patterntrack track`: live peer poses from the paired modules, served to AR apps."""

from __future__ import annotations

import time

import numpy as np
from patterntrack.links import OwnEmitterPlanner
from patterntrack.links.capture_plan import describe as describe_plan
from patterntrack.wire import type_name as wire_type_name

from .cli import CommandError
from .live import open_sources, paired_records
from .module_link import LinkError, module_hex
from .phone_stream import DEFAULT_PORT, PhoneStream, PhoneStreamError
from .session import PhoneNames, PoseLoop, SessionError, live_dots, se3
from .track_common import (
    Printer,
    add_output_options,
    check_server_options,
    device_projector,
    peer_model,
    publish,
    start_server,
)


def register(sub) -> None:
    p = sub.add_parser(
        "track",
        help="track peers live with the paired modules and serve their poses to AR apps",
        description="Connect to the paired modules, run the SDK tracker on their dot frames, "
        "print live peer poses and serve them as JSON over WebSocket "
        "(see host-tools/README.md). With the phone stream (its world pose and the "
        "surface) poses are placed in the AR world and the module is sent the surface.",
    )
    p.add_argument("--module", action="append", help="paired module id (repeat; default all)")
    p.add_argument("--link", help="override the pairings' link, e.g. udp://0.0.0.0:9750")
    p.add_argument(
        "--phone-port",
        type=int,
        default=DEFAULT_PORT,
        help=f"UDP port the phone's AR app streams to (default {DEFAULT_PORT})",
    )
    p.add_argument(
        "--phone-name",
        help="this module's phone on the phone stream (default: the first phone heard); "
        "the other phones' streams tell which emitter track is which phone",
    )
    p.add_argument("--no-phone", action="store_true", help="do not listen for the phone stream")
    p.add_argument("--duration", type=float, help="stop after this many seconds (default: Ctrl-C)")
    add_output_options(p, serve_default=True)
    p.set_defaults(func=run)


def _surface_message(n: np.ndarray, d: float, surface_id: int):
    from patterntrack import wire

    s = wire.Surface()
    s.kind = "plane"
    s.surface_id = surface_id
    s.n = [float(v) for v in n]
    s.d = float(d)
    return s


def own_emitters(recs: list[dict], T_phone_ir: dict[int, np.ndarray]) -> dict:
    """Module hex -> T_ir_projector of its own phone's LiDAR (4x4), for the paired
    modules with a calibrated T_phone_ir on a phone model patterns/devices.json knows."""
    from .pair import phone_models

    phones = phone_models()
    out = {}
    for r in recs:
        mid = int(r["module_id"], 16)
        dev = phones.get(r.get("phone") or "")
        if mid in T_phone_ir and dev is not None:
            out[module_hex(mid)] = np.linalg.inv(T_phone_ir[mid]) @ device_projector(dev)
    return out


def _plan_capture(host, planner, module_id: int, track: int, phone_of_track, own_phone) -> None:
    """Sends the module a capture plan that leaves out its own phone's emitter tracks
    once they are named (and again when they change)."""
    plan = planner.observe(module_id, track, phone_of_track, own_phone)
    if plan is None:
        return
    try:
        host.send_signed(module_id, plan)
    except (KeyError, LinkError, OSError, ValueError) as e:
        print(f"warning: module {module_id:016x}: capture plan not sent: {e}")
    planner.sent(module_id, plan)
    print(f"module {module_id:016x}: capture plan: {describe_plan(plan)} "
          f"(its own phone {own_phone})")  # fmt: skip


def run(args) -> int:
    model, T_dp = peer_model(args.peer_phone)
    if not args.no_serve:
        check_server_options(args)
    recs = paired_records(args.module)
    T_phone_ir = {}
    for r in recs:
        if r.get("T_phone_ir"):
            T_phone_ir[int(r["module_id"], 16)] = se3(r["T_phone_ir"]["R"], r["T_phone_ir"]["t"])
    phone = None
    names = PhoneNames(own_emitters=own_emitters(recs, T_phone_ir))
    if not args.no_phone:
        try:
            phone = PhoneStream("0.0.0.0", args.phone_port, observer=args.phone_name)
        except PhoneStreamError as e:
            raise CommandError(str(e)) from e
        phone.on_state = lambda st: names.add_phone(
            st.name, st.received, se3(st.R_world_phone, st.t_world_phone)
        )
    sources = open_sources(recs, args.link)
    server = None if args.no_serve else start_server(args)
    loop = PoseLoop(model, T_dp, T_phone_ir)
    show = Printer(args.print_rate)
    mono_to_unix = time.time() - time.monotonic()
    for r in recs:
        print(f"module {r['module_id']} on {args.link or r['link']} (phone {r.get('phone')})")
    if phone is not None:
        print(f"listening for the phone stream on UDP port {phone.port}")
        if not T_phone_ir:
            print("note: no T_phone_ir in the pairings (run `patterntrack calibrate "
                  "extrinsics`): poses stay in the module's IR camera frame")  # fmt: skip
    end = time.monotonic() + (args.duration if args.duration else 1e12)
    last_surface: dict[int, tuple] = {}
    surface_id = 0
    warned = False
    announced: set[int] = set()  # free-running modules already named
    planner = OwnEmitterPlanner()
    start = time.monotonic()
    try:
        while time.monotonic() < end:
            state = phone.latest if phone is not None else None
            T_wp = se3(state.R_world_phone, state.t_world_phone) if state else None
            for s in sources:
                # Surface for lifting: the phone's plane moved into each module's IR frame.
                if state is not None and state.plane_n is not None:
                    for mid in s.heard:
                        if mid not in T_phone_ir:
                            continue
                        T = T_phone_ir[mid]
                        n, d = state.plane_in(T[:3, :3], T[:3, 3])
                        prev = last_surface.get(mid)
                        if (
                            prev is None
                            or np.linalg.norm(prev[0] - n) > 1e-3
                            or abs(prev[1] - d) > 1e-3
                        ):
                            surface_id += 1
                            try:
                                s.send_signed(mid, _surface_message(n, d, surface_id))
                            except (LinkError, OSError, ValueError) as e:
                                print(f"warning: {e}")
                            last_surface[mid] = (n, d)
                for dots in live_dots(s, 0.05):
                    if dots.module_id in s.free_running - announced:
                        announced.add(dots.module_id)
                        print(f"module {dots.module_id:016x}: free-running emitters (lock "
                              "labels): one tracker per emitter track")  # fmt: skip
                    for pose in loop.update(dots, T_wp):
                        observer = phone.observer if phone is not None else None
                        phone_of_track = names.name(pose, observer)
                        if pose.emitter_track is not None and phone is not None:
                            _plan_capture(s, planner, dots.module_id, pose.emitter_track,
                                          phone_of_track, phone.observer)  # fmt: skip
                        show(pose)
                        publish(server, pose, pose.t + mono_to_unix)
            if not warned and time.monotonic() - start > 5 and not any(s.heard for s in sources):
                print("no paired module heard for 5 s: is it powered and sending to this host? "
                      "(`patterntrack pair --scan`)")  # fmt: skip
                warned = True
    except KeyboardInterrupt:
        pass
    except SessionError as e:
        raise CommandError(str(e)) from e
    finally:
        for s in sources:
            s.link.close()
        if phone is not None:
            phone.close()
        if server is not None:
            server.stop()
    took = time.monotonic() - start
    print(f"tracked {loop.frames} frames in {took:.1f} s: {loop.poses} poses, "
          f"{loop.misses} frames without a pose")  # fmt: skip
    for why, n in sorted(loop.reasons.items(), key=lambda kv: -kv[1]):
        print(f"  no pose: {why} ({n} frames)")
    if split := loop.describe_split():
        print(split)
    refused: dict[str, int] = {}
    for s in sources:
        for _, a in s.acks:
            if int(a.code) != 0:
                kind = wire_type_name(a.acked_type)
                refused[kind] = refused.get(kind, 0) + 1
    for kind, n in sorted(refused.items()):
        hint = ("the module does not lock on to free-running emitters"
                if kind == "capture_plan" else "run `patterntrack pair --verify ID`")  # fmt: skip
        print(f"warning: the module refused {n} {kind} messages: {hint}")
    return 0
