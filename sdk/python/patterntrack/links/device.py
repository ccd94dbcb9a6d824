"""What the serial and HID links share: one device that comes and goes.

A DeviceLink owns at most one open device handle. It opens it lazily, at most every
`retry_interval` seconds; a failed read or write closes it (stats['disconnects']) and
resets the subclass's parser so no bytes of the old connection join the new one. One
module speaks through the device at a time: a new module id, or the same module after a
reconnect, starts a new session (stats['module_changes'] counts the id changes)."""

from __future__ import annotations

import time
from collections.abc import Iterable
from typing import Any

from .. import wire
from .base import Link


class DeviceLink(Link):
    """Subclasses implement _open_device, _close_device, _read_chunk (bytes within a
    timeout, raising one of `errors` when the device fails), _write_all, _unpack (bytes
    -> message units) and _reset_parser; `source` names the device in Received items."""

    errors: tuple[type[BaseException], ...] = (OSError,)

    def __init__(
        self, paired: Iterable[int] | None, accept_any: bool, retry_interval: float
    ) -> None:
        super().__init__(paired, accept_any)
        self.retry_interval = retry_interval
        self._handle: Any = None
        self.source: Any = None
        self._current: int | None = None  # module id on the device now
        self._next_try = 0.0

    # -- for subclasses -------------------------------------------------------------------
    def _open_device(self) -> tuple[Any, Any] | None:
        """(handle, source) of the opened device, or None (counted as an open failure)."""
        raise NotImplementedError

    def _close_device(self, handle: Any) -> None:
        raise NotImplementedError

    def _read_chunk(self, handle: Any, timeout: float) -> bytes:
        raise NotImplementedError

    def _write_all(self, handle: Any, data: bytes) -> None:
        raise NotImplementedError

    def _unpack(self, data: bytes) -> list[bytes]:
        raise NotImplementedError

    def _reset_parser(self) -> None:
        raise NotImplementedError

    # -- shared ---------------------------------------------------------------------------
    @property
    def connected(self) -> bool:
        return self._handle is not None

    def _try_open(self) -> bool:
        if self._handle is not None:
            return True
        if time.monotonic() < self._next_try:
            return False
        self._next_try = time.monotonic() + self.retry_interval
        opened = self._open_device()
        if opened is None:
            self.stats["open_failures"] += 1
            return False
        self._handle, self.source = opened
        self._reset_parser()
        self._current = None
        self.stats["opens"] += 1
        return True

    def _close_quietly(self) -> None:
        """Closes the device if open; a device that is already gone may fail to close."""
        if self._handle is not None:
            try:
                self._close_device(self._handle)
            except self.errors:
                pass
        self._handle = None

    def _drop(self) -> None:
        self._close_quietly()
        self._reset_parser()
        self._current = None
        self.stats["disconnects"] += 1

    def feed(self, data: bytes, rx_ns: int | None = None) -> list[tuple[bytes, Any, int]]:
        """Parser step for bytes read from the device (also usable without a device)."""
        units = self._unpack(bytes(data))
        rx = rx_ns if rx_ns is not None else time.monotonic_ns()
        return [(m, self.source, rx) for m in units]

    def _read_units(self, timeout: float) -> list[tuple[bytes, Any, int]]:
        deadline = time.monotonic() + timeout
        while True:
            if self._try_open():
                try:
                    data = self._read_chunk(
                        self._handle, max(0.0, min(deadline - time.monotonic(), 0.1))
                    )
                except self.errors:
                    self._drop()
                    data = b""
                if data:
                    out = self.feed(data)
                    if out:
                        return out
            else:
                time.sleep(min(self.retry_interval, max(0.0, deadline - time.monotonic())))
            if time.monotonic() >= deadline:
                return []

    def _session_for(self, msg: wire.Message, source: Any) -> int:
        if self._current != msg.module_id:
            if self._current is not None:
                self.stats["module_changes"] += 1
            self._current = msg.module_id
            return self._new_session(msg.module_id)
        return self._session_of(msg.module_id)

    def send(self, data: bytes, module_id: int) -> None:
        if not self._try_open():
            raise ConnectionError(f"{self.source or self.describe()}: module not connected")
        try:
            self._write_all(self._handle, data)
        except self.errors as e:
            self._drop()
            raise ConnectionError(f"{self.describe()}: write failed: {e}") from e

    def describe(self) -> str:
        """The device the link looks for, for messages."""
        return type(self).__name__

    def close(self) -> None:
        super().close()
        self._close_quietly()
