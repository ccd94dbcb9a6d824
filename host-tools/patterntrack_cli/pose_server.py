"""Peer poses for AR apps: a WebSocket server sending one JSON text message per pose.

Listens on ws://127.0.0.1:8765 by default (loopback: apps on this machine). On a LAN
address (a phone's app on the network) it serves only over TLS (wss://, a certificate
and key you give) unless told otherwise, and a client that is not on this machine
must present an app token issued by `patterntrack pair` (`?token=...` in the URL, or
an `Authorization: Bearer ...` header); loopback clients need none.

On connect a client receives a `hello`, then the latest pose of every peer, then every
new pose as it is estimated:

    {"type": "hello", "version": 2, "frame": "module_ir" | "phone_world",
     "axes": "x right, y down, z forward", "units": "metres, seconds",
     "quaternion_order": "x, y, z, w"}
    {"type": "pose", "peer": "00000000c0ffee01/slot1", "module": "00000000c0ffee01",
     "frame": "module_ir" | "phone_world",  # the frame of THIS pose
     "timestamp": 1765545600.123456,   # Unix time (s) of the frame's exposure
     "position": [x, y, z],            # metres, peer device origin in `frame`
     "quaternion": [qx, qy, qz, qw],   # peer device orientation in `frame` (unit)
     "quality": 0.93,                  # 0..1, higher is better (inlier share, residual)
     "inliers": 121, "rms": 0.0021,    # matched dots, residual metres
     "emitter_track": 3,               # only from a module locked on to free-running
     "emission_index": 901,            #   emitters: its emitter track and emission
     "dots_left_out": 12,              #   index, and dots of other bands not used
     "phone": "alice"}                 # once told: the paired phone this track is
    {"type": "lost", "peer": "...", "timestamp": ...}   # the peer was not found

Every pose names its frame: "phone_world" once the host has this phone's world pose
from the phone stream and the module's T_phone_ir (positions then sit in the AR
session's world, with the OpenCV axes above; see host-tools/examples for Unity and
WebXR axes), else "module_ir" (the module's IR camera frame). The hello's `frame` is
that of the latest pose ("module_ir" before the first). A free-running module's peers
are named "<module>/emitter<track>" (the module's emitter track), a controlled one's
"<module>/slot<slot>"; a free-running peer's pose carries `phone` once its motion
matches that phone's own stream (`patterntrack.peer_identity`). Messages from clients are
ignored except {"type": "ping"}, answered with {"type": "pong"}.

Plain HTTP GET requests (no WebSocket upgrade) to `/` and `/pose_client.mjs` get the
example page and client of host-tools/examples, so a phone's browser can open the
page from the same origin (and certificate) as the pose stream.
"""

from __future__ import annotations

import asyncio
import hmac
import ipaddress
import json
import ssl
import threading
from http import HTTPStatus
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

import numpy as np
from websockets.asyncio.server import ServerConnection, serve
from websockets.datastructures import Headers
from websockets.exceptions import ConnectionClosed
from websockets.http11 import Request, Response

PROTOCOL_VERSION = 2  # 2: every pose carries its "frame"
AXES = "x right, y down, z forward"
EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
# Files served to plain HTTP GETs: path -> (file in EXAMPLES, content type).
PAGES = {
    "/": ("pose_page.html", "text/html; charset=utf-8"),
    "/pose_client.mjs": ("pose_client.mjs", "text/javascript; charset=utf-8"),
}


def is_loopback(host: str) -> bool:
    """True for an address (or "localhost") that only this machine can reach."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.split("%")[0]).is_loopback
    except ValueError:
        return False


def tls_context(cert: Path, key: Path) -> ssl.SSLContext:
    """Server TLS context from a PEM certificate (chain) and its private key; raises
    ValueError with what to fix."""
    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    ctx.minimum_version = ssl.TLSVersion.TLSv1_2
    try:
        ctx.load_cert_chain(str(cert), str(key))
    except FileNotFoundError as e:
        raise ValueError(f"{e.filename}: no such file") from None
    except (ssl.SSLError, OSError) as e:
        raise ValueError(f"cannot use {cert} / {key} as a TLS certificate and key: {e}") from None
    return ctx


def quaternion_xyzw(R: np.ndarray) -> list[float]:
    """Unit quaternion (x, y, z, w), w >= 0, of a 3x3 rotation matrix."""
    R = np.asarray(R, dtype=np.float64)
    # Shepperd's method: pick the largest diagonal combination for stability.
    tr = np.trace(R)
    cands = [tr, R[0, 0], R[1, 1], R[2, 2]]
    k = int(np.argmax(cands))
    if k == 0:
        s = np.sqrt(tr + 1.0) * 2
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, s / 4]
    elif k == 1:
        s = np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2
        q = [s / 4, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s]
    elif k == 2:
        s = np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2
        q = [(R[0, 1] + R[1, 0]) / s, s / 4, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s]
    else:
        s = np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2
        q = [(R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, s / 4, (R[1, 0] - R[0, 1]) / s]
    q = np.asarray(q)
    q /= np.linalg.norm(q)
    if q[3] < 0:
        q = -q
    return [float(v) for v in q]


def pose_message(
    peer: str,
    module: str,
    timestamp: float,
    R: np.ndarray,
    t: np.ndarray,
    quality: float,
    inliers: int = 0,
    rms: float = 0.0,
    frame: str = "module_ir",
    emitter_track: int | None = None,
    emission_index: int | None = None,
    dots_left_out: int = 0,
    phone: str | None = None,
) -> dict:
    msg = {
        "type": "pose",
        "peer": peer,
        "module": module,
        "frame": frame,
        "timestamp": round(float(timestamp), 6),
        "position": [round(float(v), 6) for v in np.asarray(t).ravel()],
        "quaternion": [round(v, 7) for v in quaternion_xyzw(R)],
        "quality": round(float(np.clip(quality, 0.0, 1.0)), 4),
        "inliers": int(inliers),
        "rms": round(float(rms), 6),
    }
    if emitter_track is not None:
        msg["emitter_track"] = int(emitter_track)
        msg["emission_index"] = int(emission_index) if emission_index is not None else None
        msg["dots_left_out"] = int(dots_left_out)
    if phone is not None:
        msg["phone"] = phone
    return msg


class PoseServer:
    """Runs the WebSocket server in a background thread; `publish` from any thread.

    `tls`: an ssl.SSLContext to serve wss:// (required by the caller's policy for
    LAN binds). `tokens`: app tokens that clients not on this machine must present;
    with none, only loopback clients are let in."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 8765,
        tls: ssl.SSLContext | None = None,
        tokens: set[str] | frozenset[str] = frozenset(),
    ):
        self.host, self.requested_port, self.frame = host, port, "module_ir"
        self.tls, self.tokens = tls, frozenset(tokens)
        self.refused = 0  # connections refused for a missing or wrong token
        self.port: int | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._clients: set[ServerConnection] = set()
        self._latest: dict[str, str] = {}
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._stop: asyncio.Event | None = None
        self._error: BaseException | None = None
        self.sent = 0

    def hello(self) -> dict:
        return {
            "type": "hello",
            "version": PROTOCOL_VERSION,
            "frame": self.frame,
            "axes": AXES,
            "units": "metres, seconds",
            "quaternion_order": "x, y, z, w",
        }

    def _authorised(self, connection: ServerConnection, request: Request) -> bool:
        peer = connection.remote_address[0] if connection.remote_address else ""
        if is_loopback(str(peer)):
            return True
        given = parse_qs(urlsplit(request.path).query).get("token", [""])[0]
        auth = request.headers.get("Authorization", "")
        if auth.lower().startswith("bearer "):
            given = auth[7:].strip()
        return bool(given) and any(hmac.compare_digest(given, t) for t in self.tokens)

    def _process_request(self, connection: ServerConnection, request: Request):
        if not self._authorised(connection, request):
            self.refused += 1
            return connection.respond(
                HTTPStatus.UNAUTHORIZED,
                "an app token is required: ?token=... from `patterntrack pair --show-token ID`\n",
            )
        if request.headers.get("Upgrade", "").lower() == "websocket":
            return None
        page = PAGES.get(urlsplit(request.path).path)
        if page is None:
            return connection.respond(HTTPStatus.NOT_FOUND, "not found\n")
        try:
            body = (EXAMPLES / page[0]).read_bytes()
        except OSError:
            return connection.respond(HTTPStatus.NOT_FOUND, f"{page[0]} is not installed\n")
        headers = Headers([("Content-Type", page[1]), ("Content-Length", str(len(body))),
                           ("Cache-Control", "no-store")])  # fmt: skip
        return Response(200, "OK", headers, body)

    async def _handler(self, ws: ServerConnection) -> None:
        # Registered before the hello goes out, so no pose published meanwhile is missed;
        # the hello is written first (send writes before it yields).
        self._clients.add(ws)
        latest = list(self._latest.values())
        await ws.send(json.dumps(self.hello()))
        for text in latest:
            await ws.send(text)
        try:
            async for msg in ws:
                try:
                    req = json.loads(msg)
                except (TypeError, ValueError):
                    continue
                if isinstance(req, dict) and req.get("type") == "ping":
                    await ws.send(json.dumps({"type": "pong"}))
        except ConnectionClosed:
            pass
        finally:
            self._clients.discard(ws)

    async def _main(self) -> None:
        self._stop = asyncio.Event()
        try:
            async with serve(
                self._handler,
                self.host,
                self.requested_port,
                ssl=self.tls,
                process_request=self._process_request,
            ) as server:
                self.port = server.sockets[0].getsockname()[1]
                self._ready.set()
                await self._stop.wait()
        except OSError as e:
            self._error = e
            self._ready.set()

    def start(self) -> PoseServer:
        """Start listening; raises OSError (e.g. port in use) from the caller's thread."""

        def run() -> None:
            self._loop = asyncio.new_event_loop()
            self._loop.run_until_complete(self._main())
            self._loop.close()

        self._thread = threading.Thread(target=run, name="pose-server", daemon=True)
        self._thread.start()
        self._ready.wait(10)
        if self._error is not None:
            raise self._error
        if self.port is None:
            raise OSError("the pose server did not start within 10 s")
        return self

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{'wss' if self.tls else 'ws'}://{host}:{self.port}"

    @property
    def clients(self) -> int:
        return len(self._clients)

    def publish(self, message: dict) -> None:
        """Send one message to every connected client (and keep a peer's latest pose)."""
        text = json.dumps(message)
        if message.get("type") == "pose" and "frame" in message:
            self.frame = message["frame"]
        if message.get("type") in ("pose", "lost") and "peer" in message:
            self._latest[message["peer"]] = text
        if self._loop is None:
            return
        self.sent += 1
        self._loop.call_soon_threadsafe(self._broadcast, text)

    def _broadcast(self, text: str) -> None:
        for ws in list(self._clients):
            asyncio.ensure_future(self._send(ws, text))

    async def _send(self, ws: ServerConnection, text: str) -> None:
        try:
            await ws.send(text)
        except ConnectionClosed:
            self._clients.discard(ws)

    def stop(self) -> None:
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        if self._thread is not None:
            self._thread.join(5)

    def __enter__(self) -> PoseServer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
