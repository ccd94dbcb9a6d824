"""HID link: the module's USB HID gadget through hidapi (the `hid` module)."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from .. import wire
from .device import DeviceLink

# USB ids of the module's gadget (firmware/system/usb-gadget.sh); override per call.
DEFAULT_VID = 0x1D6B  # Linux Foundation (gadget default)
DEFAULT_PID = 0x0104  # multifunction composite gadget


class NoDeviceError(ConnectionError):
    """No HID device matched; the message says what was searched and what was found."""


def _hid():
    try:
        import hid  # hidapi
    except ImportError as e:  # hidapi is a package dependency; say so if it is missing
        raise NoDeviceError("the hidapi Python package is not installed") from e
    return hid


def find_devices(vid: int = DEFAULT_VID, pid: int = DEFAULT_PID) -> list[dict]:
    """hidapi enumeration of the module's gadget (list of hidapi device dicts)."""
    return list(_hid().enumerate(vid, pid))


class HidLink(DeviceLink):
    """Reads fixed-size input reports from the module's HID gadget and reassembles
    messages (``wire.HidReassembler``). Host -> module messages go out as output reports
    (report ID 0 prefixed, as hidapi wants for unnumbered reports).

    When the device goes away (read error) it is closed and looked up again every
    `retry_interval` s while recv() waits; a reassembly in progress is dropped and the next
    message starts a new session. `path` picks one device when several modules are
    plugged in; without it the first match of vid/pid is used. The constructor raises
    NoDeviceError when nothing matches (pass wait=True to wait for the module instead)."""

    def __init__(
        self,
        vid: int = DEFAULT_VID,
        pid: int = DEFAULT_PID,
        path: bytes | None = None,
        report_size: int = wire.HID_REPORT_LARGE,
        paired: Iterable[int] | None = None,
        accept_any: bool = False,
        retry_interval: float = 0.5,
        wait: bool = False,
    ) -> None:
        super().__init__(paired, accept_any, retry_interval)
        if report_size not in (wire.HID_REPORT_SMALL, wire.HID_REPORT_LARGE):
            raise ValueError("report_size must be 64 or 1024")
        self.vid, self.pid, self.path = vid, pid, path
        self.report_size = report_size
        self._reasm = wire.HidReassembler(report_size)
        if not self._try_open() and not wait:
            raise NoDeviceError(self._describe_missing())

    def describe(self) -> str:
        return (
            f"HID path {self.path!r}"
            if self.path
            else (f"HID vid {self.vid:#06x} pid {self.pid:#06x}")
        )

    def _describe_missing(self) -> str:
        found = find_devices(0, 0)
        where = f"path {self.path!r}" if self.path else f"vid {self.vid:#06x} pid {self.pid:#06x}"
        if not found:
            return f"no HID device with {where}: hidapi sees no HID devices at all"
        names = ", ".join(
            f"{d.get('vendor_id', 0):04x}:{d.get('product_id', 0):04x} "
            f"{d.get('product_string') or '?'}"
            for d in found[:8]
        )
        return f"no HID device with {where}; present: {names}"

    def _open_device(self) -> tuple[Any, Any] | None:
        hid = _hid()
        if self.path is None:
            matches = find_devices(self.vid, self.pid)
            if not matches:
                return None
            path = matches[0]["path"]
        else:
            path = self.path
        dev = hid.device()
        try:
            dev.open_path(path)
        except OSError:
            return None
        return dev, path

    def _close_device(self, handle: Any) -> None:
        handle.close()

    def _read_chunk(self, handle: Any, timeout: float) -> bytes:
        return bytes(handle.read(self.report_size, int(timeout * 1000)))

    def _write_all(self, handle: Any, data: bytes) -> None:
        for report in wire.fragment_hid(data, self.report_size):
            handle.write(b"\x00" + report)

    def _unpack(self, data: bytes) -> list[bytes]:
        err, msg = self._reasm.feed(data)
        if err != wire.Error.OK:
            self.stats["fragment_errors"] += 1
        return [] if msg is None else [msg]

    def _reset_parser(self) -> None:
        self._reasm.reset()

    def receive_report(self, report: bytes) -> list:
        """Reassemble, decode and filter one input report (Received items it completed)."""
        out = []
        for data, source, rx in self.feed(report):
            r = self._accept(data, source, rx)
            if r is not None:
                out.append(r)
        return out
