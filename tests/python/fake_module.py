"""A module stand-in speaking the real wire codec (patterntrack.wire): sends device info
and status, answers time sync, verifies authenticated config with the pairing key and
acks like patterntrackd. Used over a real UDP socket or a real pseudo-terminal."""

from __future__ import annotations

import os
import socket
import threading
import time

from patterntrack import wire


def peer_dots(R, t, plane_n=(0.0, 0.0, 1.0), plane_d=0.8):
    """Lifted dots of a peer iPhone pattern whose projector sits at (R, t) in the IR camera
    frame, landing on the plane n . x = d and seen by the module's nominal camera:
    (pixels (N, 2), points (N, 3) metres)."""
    import numpy as np
    import patterntrack as pt
    from patterntrack.camera import Camera

    rays = pt.PatternModel.builtin("iphone-lidar", "rows-2-6-10-14").rays @ np.asarray(R).T
    n = np.asarray(plane_n, float)
    s = (plane_d - n @ np.asarray(t)) / (rays @ n)
    pts = np.asarray(t) + rays * s[:, None]
    cam = Camera.module_ir()
    px = cam.project(pts)
    ok = (s > 0) & np.isfinite(px).all(axis=1) & cam.in_image(px, 2)
    return px[ok], pts[ok]


class FakeModule:
    def __init__(self, module_id: int, key: bytes | None = None):
        self.module_id = module_id
        self.frames: list | None = None  # (pixels, points) sent at ~30 Hz when set
        self.sent_frames = 0
        self.key = key
        self.verifier = wire.AuthVerifier(key, module_id, 0) if key else None
        self.applied: list = []
        self.running = True
        self.thread: threading.Thread | None = None

    # transport hooks
    def _send(self, data: bytes) -> None:
        raise NotImplementedError

    def _recv(self, timeout: float) -> list[bytes]:
        raise NotImplementedError

    def set_key(self, key: bytes) -> None:
        self.key = key
        self.verifier = wire.AuthVerifier(key, self.module_id, 0)

    def _status(self) -> bytes:
        s = wire.Status()
        s.module_time_ns = time.monotonic_ns()
        s.frame_rate_hz = 30.0
        s.flags = int(wire.StatusFlags.PAIRED) if self.verifier else 0
        return wire.encode(self.module_id, s)

    def _device_info(self) -> bytes:
        d = wire.DeviceInfo()
        d.fw_major, d.fw_minor, d.fw_patch = 1, 0, 0
        d.camera_model = "ov5647"
        d.width_px, d.height_px = 640, 360
        d.fx, d.fy, d.cx, d.cy = 500.0, 500.0, 319.5, 179.5
        d.max_dots = 1024
        return wire.encode(self.module_id, d)

    def _handle(self, data: bytes) -> None:
        err, msg = wire.try_decode(data)
        if msg is None:
            return
        if msg.type == wire.MsgType.TIME_SYNC_REQUEST:
            now = time.monotonic_ns()
            self._send(wire.encode(self.module_id, wire.answer_time_sync(msg.payload, now, now)))
            return
        if not wire.requires_auth(msg.type):
            return
        ref = msg.auth_counter or 0
        if self.verifier is None:
            code = wire.Error.AUTH_MISSING
        else:
            code = self.verifier.verify(data)
        if code == wire.Error.OK:
            self.applied.append(msg.payload)
        self._send(wire.encode(self.module_id, wire.Ack(msg.type, code, ref)))

    def _dot_frame(self) -> bytes:
        px, pts = self.frames[self.sent_frames % len(self.frames)]
        f = wire.make_dot_frame(
            self.module_id, self.sent_frames, px, pts, slot=1,
            exposure_start_ns=time.monotonic_ns(), width_px=640, height_px=360,
        )  # fmt: skip
        self.sent_frames += 1
        return wire.encode(self.module_id, f)

    def run(self) -> None:
        self._send(self._device_info())
        last = last_frame = 0.0
        while self.running:
            if time.monotonic() - last > 0.2:
                self._send(self._status())
                last = time.monotonic()
            if self.frames and time.monotonic() - last_frame > 1 / 30:
                self._send(self._dot_frame())
                last_frame = time.monotonic()
            for data in self._recv(0.01):
                self._handle(data)

    def start(self) -> FakeModule:
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.thread.start()
        return self

    def stop(self) -> None:
        self.running = False
        if self.thread:
            self.thread.join(2)


class UdpFakeModule(FakeModule):
    def __init__(self, module_id: int, host_port: int, key: bytes | None = None):
        super().__init__(module_id, key)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.dest = ("127.0.0.1", host_port)

    def _send(self, data: bytes) -> None:
        try:
            self.sock.sendto(data, self.dest)
        except OSError:
            pass

    def _recv(self, timeout: float) -> list[bytes]:
        self.sock.settimeout(timeout)
        try:
            return [self.sock.recvfrom(65536)[0]]
        except (socket.timeout, ConnectionRefusedError):
            return []

    def stop(self) -> None:
        super().stop()
        self.sock.close()


class PtyFakeModule(FakeModule):
    """The module end of a serial gadget: the pty master; the host opens the slave."""

    def __init__(self, module_id: int, key: bytes | None = None):
        super().__init__(module_id, key)
        import tty

        self.master, slave = os.openpty()
        tty.setraw(slave)
        self.device = os.ttyname(slave)
        self._slave = slave
        self.deframer = wire.Deframer()

    def _send(self, data: bytes) -> None:
        os.write(self.master, data)

    def _recv(self, timeout: float) -> list[bytes]:
        import select

        r, _, _ = select.select([self.master], [], [], timeout)
        if not r:
            return []
        try:
            chunk = os.read(self.master, 4096)
        except OSError:
            return []
        return list(self.deframer.feed(chunk))

    def stop(self) -> None:
        super().stop()
        os.close(self.master)
        os.close(self._slave)
