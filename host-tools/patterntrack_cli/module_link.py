"""Link specs for the command line, opened with the SDK's readers (patterntrack.links).

  udp://HOST:PORT   listen on HOST:PORT (the address the module's `--link udp://...`
                    sends to); replies go back to the address a module's datagrams
                    come from. One socket serves every module on it.
  serial:DEVICE     the module's USB serial gadget (CDC-ACM), e.g. /dev/ttyACM0.
  hid:PATH          the module's USB HID gadget by hidapi path (`hid:` alone: the first
                    module found by vendor/product id); 1024-byte reports (the shipped
                    gadget), `?report=64` for a full-speed gadget.

`open_link` turns a spec into a `patterntrack.links` reader and turns the reasons it
cannot be opened into messages that say what to do.
"""

from __future__ import annotations

import os

from patterntrack import links, wire

DEFAULT_UDP_PORT = 9750


class LinkError(Exception):
    """The link cannot be opened or used; the message says what to do."""


def module_hex(module_id: int) -> str:
    return f"{int(module_id):016x}"


def parse_module_id(text: str) -> int:
    t = text.strip().lower()
    if t.startswith("0x"):
        t = t[2:]
    try:
        v = int(t, 16)
    except ValueError:
        raise LinkError(f"module id {text!r} is not hexadecimal (e.g. 00000000c0ffee01)") from None
    if not 0 < v < 2**64:
        raise LinkError(f"module id {text!r} is out of range")
    return v


class ModuleLink:
    """A `patterntrack.links` reader plus the spec it was opened from."""

    def __init__(self, spec: str, inner: links.Link):
        self.spec, self.inner = spec, inner

    def recv(self, timeout: float) -> links.Received | None:
        return self.inner.recv(max(0.0, timeout))

    def send(self, module_id: int, data: bytes) -> None:
        try:
            self.inner.send(data, module_id)
        except (ValueError, ConnectionError, OSError) as e:
            raise LinkError(
                f"cannot reach module {module_hex(module_id)} on {self.spec}: {e}"
            ) from e

    def close(self) -> None:
        self.inner.close()

    def __enter__(self) -> ModuleLink:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def open_link(spec: str, paired=None) -> ModuleLink:
    """Open a link from its spec; dot frames pass only from `paired` ids (None: any)."""
    kw = {"paired": paired or (), "accept_any": paired is None}
    if spec.startswith("udp://"):
        host, _, port = spec[len("udp://") :].rpartition(":")
        try:
            p = int(port)
            if not 0 <= p <= 65535:
                raise ValueError
        except ValueError:
            raise LinkError(
                f"link {spec!r}: expected udp://HOST:PORT, e.g. udp://0.0.0.0:{DEFAULT_UDP_PORT}"
            ) from None
        try:
            return ModuleLink(spec, links.UdpLink(host.strip("[]") or "0.0.0.0", p, **kw))
        except OSError as e:
            raise LinkError(
                f"cannot listen on UDP {host}:{port} ({e.strerror}): another `patterntrack` "
                "may be running; stop it or choose another port"
            ) from None
    if spec.startswith("serial:"):
        dev = spec[len("serial:") :]
        if not os.path.exists(dev):
            raise LinkError(
                f"cannot open {dev}: no such device; is the module plugged in? "
                "(`patterntrack pair --scan` lists serial gadgets)"
            )
        if not os.access(dev, os.R_OK | os.W_OK):
            raise LinkError(f"cannot open {dev}: permission denied; add yourself to group dialout")
        return ModuleLink(spec, links.SerialLink(dev, **kw))
    if spec.startswith("hid:"):
        path, _, opt = spec[len("hid:") :].partition("?report=")
        try:
            report = int(opt) if opt else wire.HID_REPORT_LARGE  # the shipped gadget
            inner = links.HidLink(path=path.encode() or None, report_size=report, **kw)
        except ValueError as e:
            raise LinkError(f"link {spec!r}: {e}") from None
        except links.NoDeviceError as e:
            raise LinkError(
                f"{e}; check the module is plugged in and that a udev rule lets you use it"
            ) from None
        return ModuleLink(spec, inner)
    raise LinkError(
        f"link {spec!r}: use udp://HOST:PORT, serial:/dev/ttyACM0 or hid:PATH "
        "(see `patterntrack pair --scan`)"
    )
