"""What every link reader shares: decoding, the paired-module filter, sessions, a backlog."""

from __future__ import annotations

import collections
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

from .. import wire


class LinkClosed(RuntimeError):
    """The link was closed by the application."""


@dataclass
class Received:
    """One message from a module.

    module_id: sender (from the header); message: the decoded ``wire.Message``;
    host_rx_ns: ``time.monotonic_ns()`` when the bytes arrived; source: where they came
    from (UDP address, port path, HID path); session: counter that changes whenever this
    module (re)appears on the link, so frames of two connections are never taken as one
    stream."""

    module_id: int
    message: wire.Message
    host_rx_ns: int
    source: Any
    session: int

    @property
    def type(self) -> wire.MsgType:
        return self.message.type

    @property
    def payload(self) -> Any:
        return self.message.payload


@dataclass
class ModuleFilter:
    """Which modules' dot frames the host takes: the paired ids, or any when accept_any.
    Other message types (device info, status, acks, time sync) pass from every module so
    that pairing can discover modules."""

    paired: set[int] = field(default_factory=set)
    accept_any: bool = False

    def accepts(self, module_id: int, msg_type: wire.MsgType) -> bool:
        if msg_type != wire.MsgType.DOT_FRAME or self.accept_any:
            return True
        return module_id in self.paired


class Link:
    """Base of the readers. Subclasses implement _read_raw (returning (bytes, source)
    units for the codec) and send."""

    def __init__(self, paired: Iterable[int] | None = None, accept_any: bool = False) -> None:
        self.filter = ModuleFilter(set(paired or ()), accept_any)
        self.stats: collections.Counter[str] = collections.Counter()
        self._backlog: collections.deque[Received] = collections.deque()
        self._sessions: dict[int, int] = {}
        self._next_session = 1
        self._closed = False

    # -- for subclasses -------------------------------------------------------------------
    def _new_session(self, module_id: int) -> int:
        self._sessions[module_id] = self._next_session
        self._next_session += 1
        self.stats["sessions"] += 1
        return self._sessions[module_id]

    def _session_of(self, module_id: int) -> int:
        s = self._sessions.get(module_id)
        return s if s is not None else self._new_session(module_id)

    def _accept(self, data: bytes, source: Any, rx_ns: int) -> Received | None:
        err, msg = wire.try_decode(data)
        if msg is None:
            self.stats["decode_errors"] += 1
            self.stats[f"error_{wire.error_name(err)}"] += 1
            return None
        if not self.filter.accepts(msg.module_id, msg.type):
            self.stats["unpaired_dropped"] += 1
            return None
        self.stats["messages"] += 1
        return Received(msg.module_id, msg, rx_ns, source, self._session_for(msg, source))

    def _session_for(self, msg: wire.Message, source: Any) -> int:
        return self._session_of(msg.module_id)

    def _read_units(self, timeout: float) -> list[tuple[bytes, Any, int]]:
        """Wait up to `timeout` s; return message units (bytes, source, host_rx_ns)."""
        raise NotImplementedError

    # -- public ---------------------------------------------------------------------------
    def read_units(self, timeout: float) -> list[tuple[bytes, Any, int]]:
        """Raw message units (bytes, source, host_rx_ns) that arrive within `timeout` s,
        not yet decoded: for a reader thread that only takes them off the link and
        leaves decoding to accept() on the consumer's thread."""
        if self._closed:
            raise LinkClosed("link is closed")
        return self._read_units(timeout)

    def accept(self, data: bytes, source: Any, rx_ns: int) -> Received | None:
        """Decode one unit from read_units (None: not a message, or filtered out)."""
        return self._accept(data, source, rx_ns)

    def recv(self, timeout: float = 1.0) -> Received | None:
        """Next accepted message, or None after `timeout` seconds."""
        if self._closed:
            raise LinkClosed("link is closed")
        deadline = time.monotonic() + timeout
        while True:
            if self._backlog:
                return self._backlog.popleft()
            for data, source, rx in self._read_units(max(0.0, deadline - time.monotonic())):
                r = self._accept(data, source, rx)
                if r is not None:
                    self._backlog.append(r)
            if self._backlog:
                return self._backlog.popleft()
            if time.monotonic() >= deadline:
                return None

    def push_back(self, item: Received) -> None:
        """Return an item to the front of the queue (for clients that wait for one type)."""
        self._backlog.appendleft(item)

    def wait_for(self, predicate, timeout: float) -> Received | None:
        """First message matching predicate within timeout; others stay queued in order."""
        deadline = time.monotonic() + timeout
        skipped: list[Received] = []
        try:
            while True:
                r = self.recv(max(0.0, deadline - time.monotonic()))
                if r is None:
                    return None
                if predicate(r):
                    return r
                skipped.append(r)
        finally:
            for s in reversed(skipped):
                self.push_back(s)

    def frames(self, timeout: float = 1.0, module_id: int | None = None) -> Iterator[Received]:
        """Dot frames (of one module if module_id is given) until `timeout` passes quietly."""
        while True:
            r = self.recv(timeout)
            if r is None:
                return
            if r.type == wire.MsgType.DOT_FRAME and module_id in (None, r.module_id):
                yield r

    def send(self, data: bytes, module_id: int) -> None:
        raise NotImplementedError

    def close(self) -> None:
        self._closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()
