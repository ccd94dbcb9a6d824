"""Serial link: the module's USB CDC-ACM gadget (e.g. /dev/ttyACM0) through pyserial."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import serial

from .. import wire
from .device import DeviceLink


class SerialLink(DeviceLink):
    """Reads the byte stream of one serial port and deframes messages.

    When the module goes away (unplug, reboot: the read fails or the port vanishes) the
    port is closed and reopened every `retry_interval` seconds while recv() waits; the
    deframer is reset so no bytes of the old connection join the new one, and the next
    message starts a new session. A port carries one module at a time: if the module id
    changes, the stream is cut there (stats['module_changes'])."""

    errors = (serial.SerialException, OSError)

    def __init__(
        self,
        port: str,
        baudrate: int = 115200,
        paired: Iterable[int] | None = None,
        accept_any: bool = False,
        retry_interval: float = 0.2,
    ) -> None:
        super().__init__(paired, accept_any, retry_interval)
        self.port = port
        self.baudrate = baudrate
        self.source = port
        self._deframer = wire.Deframer()
        self._try_open()

    def describe(self) -> str:
        return self.port

    def _open_device(self) -> tuple[Any, Any] | None:
        try:
            return serial.Serial(self.port, self.baudrate, timeout=0), self.port
        except self.errors:
            return None

    def _close_device(self, handle: Any) -> None:
        handle.close()

    def _read_chunk(self, handle: Any, timeout: float) -> bytes:
        handle.timeout = timeout
        first = handle.read(1)
        return first + (handle.read(handle.in_waiting) if first else b"")

    def _write_all(self, handle: Any, data: bytes) -> None:
        handle.write(data)
        handle.flush()

    def _unpack(self, data: bytes) -> list[bytes]:
        return self._deframer.feed(data)

    def _reset_parser(self) -> None:
        self._deframer.reset()
