"""The phone data stream: how the host learns the surface and the phone's world pose.

The phone's AR app sends one JSON object per UDP datagram to the host (default port
8766), at its AR frame rate or lower (10 Hz is plenty):

    {"type": "phone", "version": 1,
     "phone": "iphone-13-pro",                  # device model (patterns/devices.json)
     "name": "alice",                           # optional: this phone in the room
     "timestamp": 1765545600.123,               # Unix time (s) of the AR frame
     "T_world_phone": {"R": [[...], [...], [...]], "t": [x, y, z]},
     "plane": {"n": [nx, ny, nz], "d": d},       # optional: surface n . x = d
     "depth": {"cols": 32, "rows": 24,            # optional: low-resolution depth map
               "fx": .., "fy": .., "cx": .., "cy": .., # of the grid, pixels
               "z": [metres, row-major, 0 = none]}}

Frames: the phone camera frame uses the SDK's axes (x right, y down, z forward;
ARKit's camera frame is x right, y up, z backward: flip y and z). `T_world_phone`
maps phone-camera points into the AR world (x_world = R x_phone + t, metres), with
the world's axes turned the same way. `plane` is in the phone camera frame; `depth`
gives z along the phone camera's optical axis (a plane is fitted to it when no plane
is sent). Malformed datagrams are counted and ignored.

Several phones may stream to one host, each with its own `name` (unique in the
room; a message without one is named after its device model). The observer (the
phone whose module this host reads) is the one named by `track --phone-name`, else
the first phone heard; every other phone's poses let the host tell which emitter
track is which phone (`patterntrack.peer_identity`: the track whose pose moves the
way a phone's own stream does is that phone).

With the pairing's T_phone_ir the host turns the surface into the module IR camera
frame (for lifting dots to 3D) and places peers in the AR world.

Host -> phone: in a room too crowded for timing alone (`patterntrack.links.DutyCycle`)
the host asks phones to pause or run their ARKit session, the only control an app has
over its LiDAR emitter. It replies with one JSON datagram to the address the phone's
last datagram came from:

    {"type": "emitter", "version": 1,
     "name": "alice",                           # the phone asked (its stream's name)
     "run": false,                               # false: pause the session; true: run it
     "timestamp": 1765545600.5}                  # Unix time (s) the host asked

The app pauses or runs its session as soon as it can (taking seconds is expected) and
keeps streaming its messages meanwhile (its last pose while paused). A phone that
ignores the reply only makes the room more crowded.
"""

from __future__ import annotations

import json
import socket
import threading
import time
from dataclasses import dataclass

import numpy as np

DEFAULT_PORT = 8766


class PhoneStreamError(ValueError):
    pass


@dataclass
class PhoneState:
    phone: str  # device model
    timestamp: float
    R_world_phone: np.ndarray
    t_world_phone: np.ndarray
    plane_n: np.ndarray | None  # phone camera frame, unit
    plane_d: float | None  # metres
    received: float  # host time.monotonic() of arrival
    name: str = ""  # the phone in the room (its device model when it sends none)

    def plane_in(self, R_phone_ir: np.ndarray, t_phone_ir: np.ndarray):
        """The surface n . x = d in the IR camera frame, or None when unknown."""
        if self.plane_n is None:
            return None
        n_ir = R_phone_ir.T @ self.plane_n
        d_ir = float(self.plane_d - self.plane_n @ t_phone_ir)
        return n_ir, d_ir


def _matrix(obj, shape, what: str) -> np.ndarray:
    try:
        a = np.asarray(obj, dtype=np.float64)
    except (TypeError, ValueError):
        raise PhoneStreamError(f"{what} is not numeric") from None
    if a.shape != shape or not np.isfinite(a).all():
        raise PhoneStreamError(f"{what} must be finite with shape {shape}")
    return a


def fit_plane(depth: dict) -> tuple[np.ndarray, float]:
    """Least-squares plane n . x = d through a depth grid's points (phone frame)."""
    try:
        cols, rows = int(depth["cols"]), int(depth["rows"])
        fx, fy, cx, cy = (float(depth[k]) for k in ("fx", "fy", "cx", "cy"))
        z = np.asarray(depth["z"], dtype=np.float64)
    except (KeyError, TypeError, ValueError):
        raise PhoneStreamError("depth needs cols, rows, fx, fy, cx, cy and z") from None
    if cols <= 0 or rows <= 0 or z.size != cols * rows or fx <= 0 or fy <= 0:
        raise PhoneStreamError("depth grid size does not match z")
    v, u = np.mgrid[0:rows, 0:cols]
    z = z.reshape(rows, cols)
    ok = np.isfinite(z) & (z > 0)
    if ok.sum() < 3:
        raise PhoneStreamError("depth has fewer than 3 valid samples")
    pts = np.stack([(u[ok] - cx) / fx * z[ok], (v[ok] - cy) / fy * z[ok], z[ok]], axis=1)
    centre = pts.mean(axis=0)
    _, s, vt = np.linalg.svd(pts - centre)
    if s[1] < 1e-9:
        raise PhoneStreamError("depth samples are collinear")
    n = vt[2]
    if n @ centre < 0:
        n = -n  # normal pointing away from the camera: d > 0
    return n, float(n @ centre)


def parse(data: bytes, received: float | None = None) -> PhoneState:
    """Decode one datagram; raises PhoneStreamError with the reason."""
    try:
        msg = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        raise PhoneStreamError("not JSON") from None
    if not isinstance(msg, dict) or msg.get("type") != "phone":
        raise PhoneStreamError('not a {"type": "phone"} message')
    if msg.get("version") != 1:
        raise PhoneStreamError(f"unsupported version {msg.get('version')!r} (this host reads 1)")
    pose = msg.get("T_world_phone")
    if not isinstance(pose, dict):
        raise PhoneStreamError("T_world_phone missing")
    R = _matrix(pose.get("R"), (3, 3), "T_world_phone.R")
    if abs(np.linalg.det(R) - 1) > 1e-3 or np.abs(R.T @ R - np.eye(3)).max() > 1e-3:
        raise PhoneStreamError("T_world_phone.R is not a rotation")
    t = _matrix(pose.get("t"), (3,), "T_world_phone.t")
    n = d = None
    if msg.get("plane") is not None:
        plane = msg["plane"]
        if not isinstance(plane, dict):
            raise PhoneStreamError("plane must be an object {n, d}")
        n = _matrix(plane.get("n"), (3,), "plane.n")
        norm = np.linalg.norm(n)
        if not 0.5 < norm < 2:
            raise PhoneStreamError("plane.n must be a unit normal")
        d = float(_matrix(plane.get("d"), (), "plane.d")) / norm
        n = n / norm
    elif msg.get("depth") is not None:
        n, d = fit_plane(msg["depth"])
    try:
        ts = float(msg.get("timestamp", time.time()))
    except (TypeError, ValueError):
        raise PhoneStreamError("timestamp is not a number") from None
    model = str(msg.get("phone", ""))
    name = msg.get("name", model or "phone")
    if not isinstance(name, str) or not 0 < len(name) <= 64:
        raise PhoneStreamError("name must be a string of 1 to 64 characters")
    return PhoneState(
        model, ts, R, t, n, d, time.monotonic() if received is None else received, name
    )


class PhoneStream:
    """Listens for phone datagrams in a background thread. `latest` is the observer's
    newest state (the phone named `observer`, else the first phone heard); `on_state`,
    when set, is called (from the listening thread) with every phone's state."""

    def __init__(
        self, host: str = "0.0.0.0", port: int = DEFAULT_PORT, observer: str | None = None
    ):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((host, port))
        except OSError as e:
            self.sock.close()
            raise PhoneStreamError(
                f"cannot listen for the phone on UDP {host}:{port} ({e.strerror}); "
                "choose another --phone-port"
            ) from None
        self.port = self.sock.getsockname()[1]
        self.sock.settimeout(0.2)
        self.latest: PhoneState | None = None
        self.observer = observer
        self.names: set[str] = set()  # every phone heard
        self.addresses: dict[str, tuple] = {}  # phone name -> where its last datagram came from
        self.on_state = None
        self.received = 0
        self.rejected = 0
        self.last_error = ""
        self._running = True
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, name="phone-stream", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while self._running:
            try:
                data, source = self.sock.recvfrom(65536)
            except socket.timeout:
                continue
            except OSError:
                break
            try:
                state = parse(data)
            except PhoneStreamError as e:
                self.rejected += 1
                self.last_error = str(e)
                continue
            with self._lock:
                if self.observer is None:
                    self.observer = state.name
                if state.name == self.observer:
                    self.latest = state
                self.names.add(state.name)
                self.addresses[state.name] = source
                self.received += 1
            if self.on_state is not None:
                self.on_state(state)

    def send_emitter(self, name: str, run: bool) -> bool:
        """Ask phone `name` to run or pause its ARKit session (the `emitter` reply);
        False when that phone has not been heard."""
        with self._lock:
            address = self.addresses.get(name)
        if address is None:
            return False
        self.sock.sendto(emitter_message(name, run), address)
        return True

    def wait(self, timeout: float) -> PhoneState | None:
        end = time.monotonic() + timeout
        while time.monotonic() < end and self.latest is None:
            time.sleep(0.01)
        return self.latest

    def close(self) -> None:
        self._running = False
        self._thread.join(1)
        self.sock.close()


def emitter_message(name: str, run: bool, timestamp: float | None = None) -> bytes:
    """The host's request to a phone to run or pause its ARKit session."""
    msg = {
        "type": "emitter",
        "version": 1,
        "name": name,
        "run": bool(run),
        "timestamp": time.time() if timestamp is None else timestamp,
    }
    return json.dumps(msg).encode()


def phone_message(
    phone: str,
    R_world_phone: np.ndarray,
    t_world_phone: np.ndarray,
    plane: tuple[np.ndarray, float] | None,
    timestamp: float | None = None,
    name: str | None = None,
) -> bytes:
    msg = {
        "type": "phone",
        "version": 1,
        "phone": phone,
        "timestamp": time.time() if timestamp is None else timestamp,
        "T_world_phone": {
            "R": np.asarray(R_world_phone).tolist(),
            "t": np.asarray(t_world_phone).tolist(),
        },
    }
    if name is not None:
        msg["name"] = name
    if plane is not None:
        msg["plane"] = {"n": np.asarray(plane[0]).tolist(), "d": float(plane[1])}
    return json.dumps(msg).encode()


class SimulatedPhone:
    """Stands in for the phone's AR app: sends its pose and a table plane at `rate` Hz."""

    def __init__(
        self,
        host: str,
        port: int,
        phone: str = "iphone-13-pro",
        R_world_phone: np.ndarray | None = None,
        t_world_phone: np.ndarray | None = None,
        plane: tuple[np.ndarray, float] | None = (np.array([0.0, 0.0, 1.0]), 0.6),
        rate: float = 20.0,
    ):
        self.addr = (host, port)
        self.phone = phone
        self.R = np.eye(3) if R_world_phone is None else R_world_phone
        self.t = np.zeros(3) if t_world_phone is None else t_world_phone
        self.plane = plane
        self.period = 1.0 / rate
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._running = True
        self._thread = threading.Thread(target=self._run, name="sim-phone", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while self._running:
            self.sock.sendto(phone_message(self.phone, self.R, self.t, self.plane), self.addr)
            time.sleep(self.period)

    def close(self) -> None:
        self._running = False
        self._thread.join(1)
        self.sock.close()
