"""UDP link: the host binds one socket; modules send one message per datagram to it."""

from __future__ import annotations

import select
import socket
import sys
import time
from collections.abc import Iterable
from typing import Any

from .. import wire
from .base import Link

RECEIVE_BUFFER_BYTES = 4 << 20  # asked for: ~2 s of a phone's 7 peers at 30 FPS
SO_RCVBUFFORCE = getattr(socket, "SO_RCVBUFFORCE", 33)  # Linux: beyond rmem_max (privileged)
SO_RXQ_OVFL = getattr(socket, "SO_RXQ_OVFL", 40)  # Linux: datagrams the socket dropped
DROPS_CMSG_BYTES = socket.CMSG_SPACE(4)  # ancillary room recvmsg needs for that count


def grow_receive_buffer(sock: socket.socket, want: int) -> int:
    """Sets sock's receive buffer to want bytes, past net.core.rmem_max when the
    process may (SO_RCVBUFFORCE needs CAP_NET_ADMIN); returns the bytes the kernel
    granted (it books twice the value set, for its own overhead)."""
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, want)
    except OSError:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, want)
    return sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)


def count_socket_drops(sock: socket.socket) -> bool:
    """Asks the kernel to attach to received datagrams the count of those the socket
    dropped because its buffer was full (Linux); False where it cannot."""
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_RXQ_OVFL, 1)
    except OSError:
        return False
    return True


def receive_counting_drops(sock: socket.socket, max_bytes: int) -> tuple[bytes, Any, int | None]:
    """One datagram from sock: (its bytes, the sender's address, the socket's count of
    datagrams dropped while full, or None when the datagram carries no count, i.e.
    nothing was dropped). Raises what recvmsg raises (timeouts, a closed socket)."""
    data, ancillary, _, addr = sock.recvmsg(max_bytes, DROPS_CMSG_BYTES)
    for level, kind, value in ancillary:
        if level == socket.SOL_SOCKET and kind == SO_RXQ_OVFL and len(value) >= 4:
            return data, addr, int.from_bytes(value[:4], sys.byteorder)
    return data, addr, None


class UdpLink(Link):
    """Receives datagrams on (host, port); port 0 picks a free one (see .address).

    Modules are told apart by the module id in every header. A module id is bound to the
    address it sends from; datagrams claiming that id from another address are dropped
    (stats['address_conflicts']) until the first address has been silent for
    `stale_after` seconds. Then the module counts as reconnected (a new session), which
    is also what happens when a module reboots and sends from a new port.

    The socket asks for receive_buffer bytes (.receive_buffer: what the kernel granted);
    datagrams it had to drop while full are counted in stats['socket_drops'] (Linux)."""

    def __init__(
        self,
        host: str = "0.0.0.0",
        port: int = 0,
        paired: Iterable[int] | None = None,
        accept_any: bool = False,
        stale_after: float = 2.0,
        receive_buffer: int = RECEIVE_BUFFER_BYTES,
    ) -> None:
        super().__init__(paired, accept_any)
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        self._sock.bind((host, port))
        self._sock.setblocking(False)
        self.receive_buffer = grow_receive_buffer(self._sock, receive_buffer)  # bytes
        count_socket_drops(self._sock)
        self.stale_after = stale_after
        self._peers: dict[int, tuple[Any, float]] = {}  # module id -> (address, last seen)

    @property
    def address(self) -> tuple[str, int]:
        return self._sock.getsockname()[:2]

    def module_address(self, module_id: int) -> Any | None:
        peer = self._peers.get(module_id)
        return peer[0] if peer else None

    def add_module(self, module_id: int, address: tuple[str, int]) -> None:
        """Tell the link where a module listens before it has sent anything."""
        self._peers[module_id] = (address, 0.0)

    def forget_modules(self) -> None:
        """Drop every module's address: a module process restarted on a new port is
        taken at once, not after `stale_after` (for a host that restarts them)."""
        self._peers.clear()

    def _read_units(self, timeout: float) -> list[tuple[bytes, Any, int]]:
        out = []
        ready, _, _ = select.select([self._sock], [], [], timeout)
        if not ready:
            return out
        while True:
            try:
                data, addr, drops = receive_counting_drops(self._sock, wire.MAX_MESSAGE_BYTES + 1)
            except BlockingIOError:
                return out
            except ConnectionRefusedError:  # ICMP from an earlier send to a gone module
                self.stats["refused"] += 1
                continue
            out.append((data, addr, time.monotonic_ns()))
            if drops is not None:
                self.stats["socket_drops"] = drops

    def _session_for(self, msg: wire.Message, source: Any) -> int:
        now = time.monotonic()
        peer = self._peers.get(msg.module_id)
        if peer is None or peer[1] == 0.0:
            self._peers[msg.module_id] = (source, now)
            return (
                self._new_session(msg.module_id)
                if peer is None
                else self._session_of(msg.module_id)
            )
        addr, last = peer
        if addr == source:
            self._peers[msg.module_id] = (addr, now)
            if now - last > self.stale_after:
                return self._new_session(msg.module_id)  # came back after going away
            return self._session_of(msg.module_id)
        if now - last > self.stale_after:
            self._peers[msg.module_id] = (source, now)
            return self._new_session(msg.module_id)
        return -1  # another sender claims a live module's id

    def _accept(self, data: bytes, source: Any, rx_ns: int):
        r = super()._accept(data, source, rx_ns)
        if r is not None and r.session < 0:
            self.stats["address_conflicts"] += 1
            self.stats["messages"] -= 1
            return None
        return r

    def send(self, data: bytes, module_id: int) -> None:
        addr = self.module_address(module_id)
        if addr is None:
            raise ValueError(f"module {module_id:#x} has not been heard on this link yet")
        self._sock.sendto(data, addr)

    def close(self) -> None:
        super().close()
        self._sock.close()
