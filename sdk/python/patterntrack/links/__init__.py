"""Host link readers for the module's wire protocol (spec: sdk/wire/PROTOCOL.md).

- ``UdpLink``: one UDP socket; several modules may send to it, kept apart by module id.
- ``SerialLink``: the module's USB serial gadget through pyserial; reopens the port after
  the module goes away.
- ``HidLink``: the module's USB HID gadget through hidapi; re-enumerates after unplug.
  Both build on ``DeviceLink`` (one device that comes and goes: reopen, sessions).
- ``TimeSyncClient``: host side of the four-timestamp exchange, feeding ``wire.ClockSync``.
- ``AuthenticatedSender``: signs config / surface / slot schedule / capture plan and waits
  for the Ack.
- ``ModuleHost``: the host's end of one link: per module a time sync client (without
  waiting) and a signed sender, its acks and status; every host tool talks to modules
  through it.
- ``OwnEmitterPlanner``: the capture plan (``wire.CapturePlan``) that keeps a
  free-running module's frames off its own phone's emitter tracks.
- ``DutyCycle``: ARKit duty cycling (which phones run their sessions when) for rooms
  too crowded for timing alone.
- ``emission_dots``: the dots of one emission of a labelled dot frame (free-running
  emitters, ``frame.lock``) and its timing label for the pose ``Tracker``.

Every link returns ``Received`` items (module id, decoded message, host receive time,
session). Dot frames are accepted only from paired module ids unless the link was made
with ``accept_any=True``.
"""

from .base import Link, LinkClosed, ModuleFilter, Received
from .capture_plan import OwnEmitterPlanner
from .device import DeviceLink
from .duty_cycle import DutyCycle
from .emission import EmissionDots, emission_dots
from .hid import HidLink, NoDeviceError
from .host import ModuleHost
from .sender import AuthenticatedSender, ModuleRejected, next_counter
from .serial_link import SerialLink
from .timesync import TimeSyncClient
from .udp import UdpLink

__all__ = [
    "AuthenticatedSender",
    "DeviceLink",
    "DutyCycle",
    "EmissionDots",
    "HidLink",
    "Link",
    "LinkClosed",
    "ModuleFilter",
    "ModuleHost",
    "ModuleRejected",
    "NoDeviceError",
    "OwnEmitterPlanner",
    "Received",
    "SerialLink",
    "TimeSyncClient",
    "UdpLink",
    "emission_dots",
    "next_counter",
]
