"""Wire protocol v2 between module and host (spec: sdk/wire/PROTOCOL.md).

The codec is the C++ one (``patterntrack._core.wire``); this module adds Python
conveniences around it:

- ``encode(module_id, payload) -> bytes`` and ``decode(data) -> Message`` (raises
  ``WireError`` with ``.code``); ``try_decode(data) -> (Error, Message | None)`` never raises.
- ``make_dot_frame(...)`` builds a ``DotFrame`` from numpy arrays; ``frame.pixels`` (N, 2)
  px, ``frame.points`` (N, 3) metres (module IR camera frame), ``frame.intensity`` (N,)
  DN, ``frame.area`` (N,) px, ``frame.quality`` (N,) ``DotQuality`` bits.
- ``frame.lock``: the passive lock's ``LockLabel`` of a frame of free-running emitters
  (emitter track, emission index, caught, locked, ``bands``; wire version 2), else None
  (reading it gives a copy: assign a whole ``LockLabel`` to change it);
  ``frame.dot_bands`` (N,) index into ``frame.lock.bands`` of each dot's band (-1: none).
- ``to_dict`` / ``from_dict``: a message payload as plain values (the test vectors' form).
- ``CapturePlan(mode, emitter_tracks)``: which of its emitter tracks a free-running module
  spends its frames on (``"all_except"`` the listed, or ``"only"`` the listed).
- ``frame_host_time``: a dot frame's exposure start in host time, with its error bound.

Times are integer nanoseconds; module times are CLOCK_MONOTONIC of the module, host
times ``time.monotonic_ns()`` of the host.
"""

from __future__ import annotations

import enum
from typing import Any, Union

import numpy as np

from ._core import wire as _w

Ack = _w.Ack
AuthSigner = _w.AuthSigner
AuthVerifier = _w.AuthVerifier
CapturePlan = _w.CapturePlan
ClockEstimate = _w.ClockEstimate
ClockSync = _w.ClockSync
Config = _w.Config
Deframer = _w.Deframer
DeviceInfo = _w.DeviceInfo
DotFrame = _w.DotFrame
Error = _w.Error
HidReassembler = _w.HidReassembler
LockBand = _w.LockBand
LockLabel = _w.LockLabel
Message = _w.Message
MsgType = _w.MsgType
SlotSchedule = _w.SlotSchedule
Status = _w.Status
Surface = _w.Surface
TimeSyncRequest = _w.TimeSyncRequest
TimeSyncResponse = _w.TimeSyncResponse
WireError = _w.WireError

answer_time_sync = _w.answer_time_sync
crc16_ccitt = _w.crc16_ccitt
crc32c = _w.crc32c
dot_frame_message_bytes = _w.dot_frame_message_bytes
encode = _w.encode
error_name = _w.error_name
fragment_hid = _w.fragment_hid
hmac_sha256 = _w.hmac_sha256
labelled_dot_frame_message_bytes = _w.labelled_dot_frame_message_bytes
requires_auth = _w.requires_auth
type_name = _w.type_name

PROTOCOL_VERSION = _w.PROTOCOL_VERSION
HEADER_BYTES = _w.HEADER_BYTES
MAX_MESSAGE_BYTES = _w.MAX_MESSAGE_BYTES
DOT_BYTES = _w.DOT_BYTES
MAX_DOTS = _w.MAX_DOTS
MAX_LOCK_BANDS = _w.MAX_LOCK_BANDS
HID_REPORT_SMALL = _w.HID_REPORT_SMALL
HID_REPORT_LARGE = _w.HID_REPORT_LARGE

Payload = Union[
    DeviceInfo,
    DotFrame,
    Status,
    Ack,
    TimeSyncResponse,
    Config,
    Surface,
    SlotSchedule,
    TimeSyncRequest,
    CapturePlan,
]


class DotQuality(enum.IntFlag):
    """Per-dot bits (pt::DotQuality)."""

    LIFTED = 1 << 0
    FROM_DEPTH = 1 << 1
    SATURATED = 1 << 2
    DEPTH_EDGE = 1 << 3
    IMAGE_BORDER = 1 << 4


class FrameFlags(enum.IntFlag):
    """Per-frame bits (pt::FrameFlags)."""

    PARTIAL = 1 << 0
    COLLISION_SUSPECTED = 1 << 1
    NO_SURFACE = 1 << 2
    SATURATED = 1 << 3
    DOTS_TRUNCATED = 1 << 4


class StatusFlags(enum.IntFlag):
    SLOT_LOCKED = 1 << 0
    SURFACE_SET = 1 << 1
    PAIRED = 1 << 2
    TIME_SYNCED = 1 << 3
    CAMERA_ERROR = 1 << 4


class ConfigFlags(enum.IntFlag):
    STREAM_ENABLED = 1 << 0
    SEND_UNLIFTED = 1 << 1


def try_decode(data: bytes) -> tuple[Error, Message | None]:
    """Decode one message; (Error.OK, Message) or (error, None). Never raises on bad bytes."""
    return _w.decode_result(bytes(data))


def decode(data: bytes) -> Message:
    """Decode one message or raise WireError naming the problem (``.code`` is an Error)."""
    err, msg = _w.decode_result(bytes(data))
    if msg is None:
        raise WireError(f"decode: {error_name(err)} ({len(data)} bytes)", err)
    return msg


def make_dot_frame(
    module_id: int,
    sequence: int,
    pixels: Any,
    points: Any | None = None,
    intensity: Any | None = None,
    area: Any | None = None,
    quality: Any | None = None,
    **fields: Any,
) -> DotFrame:
    """A DotFrame from arrays: pixels (N, 2) px; points (N, 3) metres (default zeros);
    intensity (N,) DN; area (N,) px; quality (N,) DotQuality bits (default LIFTED when
    points are given, else 0). Other DotFrame fields by keyword (slot, exposure_start_ns,
    row_time_ns, exposure_us, flags, width_px, height_px, lock)."""
    px = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    n = len(px)
    pts = np.zeros((n, 3)) if points is None else np.asarray(points, dtype=np.float64)
    if quality is None:
        quality = np.full(n, int(DotQuality.LIFTED) if points is not None else 0)
    f = DotFrame()
    f.module_id = module_id
    f.sequence = sequence
    for k, v in fields.items():
        if not hasattr(f, k) or k in _DOT_ARRAYS:
            raise TypeError(f"DotFrame has no field {k!r}")
        setattr(f, k, v)
    f.set_dots(
        px,
        pts,
        np.zeros(n) if intensity is None else intensity,
        np.zeros(n, dtype=np.int64) if area is None else area,
        quality,
    )
    return f


def frame_host_time(frame: DotFrame, sync: ClockSync, row: float = 0.0) -> tuple[int, float]:
    """Host time (ns) when row `row` of the frame started its exposure, and the error bound
    (ns) of that conversion. Raises ValueError before the first time sync exchange."""
    module_ns = frame.exposure_start_ns + int(round(row * frame.row_time_ns))
    return sync.module_to_host(module_ns)


# ---- plain-value form (test vectors, logs) ------------------------------------------------

_DOT_ARRAYS = ("pixels", "points", "intensity", "area", "quality")
_FIELDS: dict[type, tuple[str, ...]] = {
    DeviceInfo: (
        "fw_major",
        "fw_minor",
        "fw_patch",
        "camera_model",
        "width_px",
        "height_px",
        "fisheye",
        "fx",
        "fy",
        "cx",
        "cy",
        "dist",
        "max_dots",
    ),
    DotFrame: (
        "sequence",
        "slot",
        "flags",
        "exposure_start_ns",
        "row_time_ns",
        "exposure_us",
        "width_px",
        "height_px",
    ),
    Status: (
        "module_time_ns",
        "frames_captured",
        "frames_sent",
        "frames_dropped",
        "auth_rejects",
        "frame_rate_hz",
        "temperature_c",
        "flags",
    ),
    Ack: ("acked_type", "code", "ref"),
    TimeSyncResponse: ("request_id", "t1_host_ns", "t2_module_ns", "t3_module_ns"),
    TimeSyncRequest: ("request_id", "t1_host_ns"),
    Config: (
        "exposure_us",
        "frame_rate_hz",
        "analog_gain",
        "max_dots",
        "threshold_dn",
        "min_area_px",
        "max_area_px",
        "status_period_ms",
        "flags",
    ),
    SlotSchedule: ("superframe_start_ns", "slot_duration_ns", "capture_slot", "slot_owner"),
    CapturePlan: ("mode", "emitter_tracks"),
}
_LOCK = ("emitter", "emission_index", "predicted_start_ns", "caught", "locked")
_BAND = ("first_row_px", "last_row_px", "emitter", "emission_index", "several")
_PLANE = ("surface_id", "kind", "n", "d")
_GRID = ("surface_id", "kind", "cols", "rows", "image_w", "image_h", "depth_m")
_BY_NAME = {
    "device_info": DeviceInfo,
    "dot_frame": DotFrame,
    "status": Status,
    "ack": Ack,
    "time_sync_response": TimeSyncResponse,
    "config": Config,
    "surface": Surface,
    "slot_schedule": SlotSchedule,
    "time_sync_request": TimeSyncRequest,
    "capture_plan": CapturePlan,
}


def _plain(v: Any) -> Any:
    if isinstance(v, (_w.MsgType, _w.Error)):
        return int(v)
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return v


def payload_type_name(payload: Payload) -> str:
    for name, cls in _BY_NAME.items():
        if isinstance(payload, cls):
            return name
    raise TypeError(f"not a wire payload: {type(payload).__name__}")


def to_dict(payload: Payload) -> dict[str, Any]:
    """Payload fields as plain Python values (lists, ints, floats, str, None)."""
    if isinstance(payload, Surface):
        names = _PLANE if payload.kind == "plane" else _GRID
    else:
        names = _FIELDS[type(payload)]
    d = {k: _plain(getattr(payload, k)) for k in names}
    if isinstance(payload, DotFrame):
        for k in _DOT_ARRAYS:
            d[k] = _plain(getattr(payload, k))
        if payload.lock is not None:
            d["lock"] = _lock_to_dict(payload.lock)
    return d


def _lock_to_dict(label: LockLabel) -> dict[str, Any]:
    d = {k: getattr(label, k) for k in _LOCK}
    d["bands"] = [{k: getattr(b, k) for k in _BAND} for b in label.bands]
    return d


def _lock_from_dict(d: dict[str, Any]) -> LockLabel:
    label = LockLabel()
    for k, v in d.items():
        if k == "bands":
            continue
        if k not in _LOCK:
            raise ValueError(f"lock label has no field {k!r}; known: {', '.join(_LOCK)}, bands")
        setattr(label, k, v)
    bands = []
    for bd in d.get("bands", []):
        b = LockBand()
        for k, v in bd.items():
            if k not in _BAND:
                raise ValueError(f"lock band has no field {k!r}; known: {', '.join(_BAND)}")
            setattr(b, k, v)
        bands.append(b)
    label.bands = bands
    return label


def from_dict(type_name_: str, d: dict[str, Any]) -> Payload:
    """Inverse of to_dict: build a payload of the named type ('dot_frame', 'config', ...)."""
    if type_name_ not in _BY_NAME:
        raise ValueError(f"unknown message type {type_name_!r}; known: {', '.join(_BY_NAME)}")
    cls = _BY_NAME[type_name_]
    p = cls()
    for k, v in d.items():
        if k in _DOT_ARRAYS:
            continue
        if cls is DotFrame and k == "lock":
            v = None if v is None else _lock_from_dict(v)
        elif cls is Ack and k == "acked_type":
            v = MsgType(v)
        elif cls is Ack and k == "code":
            v = Error(v)
        setattr(p, k, v)
    if cls is DotFrame:
        n = len(d.get("pixels", []))
        p.set_dots(
            np.asarray(d.get("pixels", np.zeros((0, 2))), dtype=np.float64).reshape(n, 2),
            np.asarray(d.get("points", np.zeros((n, 3))), dtype=np.float64).reshape(n, 3),
            np.asarray(d.get("intensity", np.zeros(n)), dtype=np.float64),
            np.asarray(d.get("area", np.zeros(n)), dtype=np.int64),
            np.asarray(d.get("quality", np.zeros(n)), dtype=np.int64),
        )
    return p
