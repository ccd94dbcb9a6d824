"""Options and set-up shared by `track` and `replay`: the peer device model, the pose
server (address, TLS, app tokens), and printing poses."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from . import pairing_store as store
from .cli import CommandError, UsageError
from .pose_server import PoseServer, is_loopback, pose_message, tls_context
from .session import PeerPose, se3


def add_output_options(p, serve_default: bool) -> None:
    p.add_argument(
        "--peer-phone",
        default="iphone-13-pro",
        help="device model of the peers (sets their pattern and projector offset); "
        "default iphone-13-pro; see `patterntrack pair --list-phones`",
    )
    if serve_default:
        p.add_argument(
            "--no-serve", action="store_true", help="do not run the WebSocket pose server"
        )
    else:
        p.add_argument("--serve", action="store_true", help="also serve poses over WebSocket")
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="pose server address (default 127.0.0.1: apps on this machine); 0.0.0.0 or a "
        "LAN address for a phone's app (needs --tls-cert/--tls-key)",
    )
    p.add_argument("--port", type=int, default=8765, help="pose server port (default 8765)")
    p.add_argument("--tls-cert", type=Path, help="PEM certificate (chain) to serve wss://")
    p.add_argument("--tls-key", type=Path, help="PEM private key of --tls-cert")
    p.add_argument(
        "--insecure-lan",
        action="store_true",
        help="allow a non-loopback --host without TLS (poses and app tokens then cross the "
        "network in the clear)",
    )
    p.add_argument(
        "--print-rate",
        type=float,
        default=2.0,
        help="poses printed per second and peer (0 = none); all poses are served",
    )


def device_projector(dev: dict) -> np.ndarray:
    """T_device_projector (4x4) of a phone model's entry in patterns/devices.json."""
    T = dev["T_device_projector"]
    return se3(T["R"], T["t"])


def peer_model(name: str):
    import patterntrack as pt

    from .pair import phone_models

    phones = phone_models()
    if name not in phones:
        raise CommandError(
            f"unknown --peer-phone {name!r}; choose one of {', '.join(sorted(phones))}"
        )
    dev = phones[name]
    return pt.PatternModel.builtin(dev["pattern"]), device_projector(dev)


def app_tokens() -> set[str]:
    """The app tokens `pair` issued (one per pairing); never a module's key."""
    return {r["app_token"] for r in store.list_records() if r.get("app_token")}


def check_server_options(args) -> None:
    """Refuse a LAN bind without TLS (unless --insecure-lan) before anything is opened."""
    if (args.tls_cert is None) != (args.tls_key is None):
        raise UsageError("give both --tls-cert and --tls-key")
    local = is_loopback(args.host)
    if not local and args.tls_cert is None and not args.insecure_lan:
        raise UsageError(
            f"--host {args.host} is reachable from the network: serve it over TLS with "
            "--tls-cert CERT.pem --tls-key KEY.pem (or pass --insecure-lan to send poses "
            "and app tokens in the clear)"
        )


def start_server(args) -> PoseServer:
    """The pose server as the options ask: loopback clients need nothing, others an
    app token."""
    check_server_options(args)
    local = is_loopback(args.host)
    tls = None
    if args.tls_cert is not None:
        try:
            tls = tls_context(args.tls_cert, args.tls_key)
        except ValueError as e:
            raise CommandError(str(e)) from None
    tokens = app_tokens()
    server = PoseServer(args.host, args.port, tls, tokens)
    try:
        server.start()
    except OSError as e:
        raise CommandError(
            f"cannot serve poses on {args.host}:{args.port} ({e.strerror or e}): another "
            "`patterntrack track` may be running; stop it or pass --port"
        ) from None
    print(f"serving poses on {server.url}")
    if not local:
        if tokens:
            print(f"  clients not on this machine need an app token ({len(tokens)} issued; "
                  "`patterntrack pair --show-token ID`)")  # fmt: skip
        else:
            print("  warning: no pairing has an app token, so only apps on this machine "
                  "can connect: pair the module again to issue one")  # fmt: skip
    return server


class Printer:
    def __init__(self, rate: float, stream=None):
        self.period = 1.0 / rate if rate > 0 else None
        self.last: dict[str, float] = {}
        self.stream = stream or sys.stdout

    def __call__(self, p: PeerPose) -> None:
        if self.period is None:
            return
        now = time.monotonic()
        if now - self.last.get(p.peer, -1e9) < self.period:
            return
        self.last[p.peer] = now
        x, y, z = p.T[:3, 3]
        ang = np.degrees(np.arccos(np.clip((np.trace(p.T[:3, :3]) - 1) / 2, -1, 1)))
        emission = ""
        if p.emitter_track is not None:
            emission = f"  emission {p.emission_index}"
            if p.dots_left_out:
                emission += f" ({p.dots_left_out} dots of other bands left out)"
            if p.phone is not None:
                emission += f"  phone {p.phone}"
        self.stream.write(
            f"{p.peer:<26} t={p.t:14.3f}  pos ({x:+.3f}, {y:+.3f}, {z:+.3f}) m  "
            f"rot {ang:6.1f} deg  dots {p.inliers:3d}  quality {p.quality:.2f}  "
            f"[{p.frame}]{emission}\n"
        )
        self.stream.flush()


def publish(server: PoseServer | None, p: PeerPose, timestamp: float) -> None:
    if server is not None:
        server.publish(
            pose_message(
                p.peer,
                p.module,
                timestamp,
                p.T[:3, :3],
                p.T[:3, 3],
                p.quality,
                p.inliers,
                p.rms,
                p.frame,
                p.emitter_track,
                p.emission_index,
                p.dots_left_out,
                p.phone,
            )  # fmt: skip
        )
