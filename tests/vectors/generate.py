"""Writes the wire protocol test vectors: <name>.bin (the bytes) and <name>.json (what
they mean), plus README.md listing them.

The .bin files are committed and pinned: the C++ (tests/cpp/wire/test_vectors.cpp) and
Python (tests/python/test_wire_vectors.py) tests decode them and must re-encode to the
same bytes. Rerun this only on a deliberate protocol change (which bumps the version;
version 2 added dot_frame_labelled and the err_lock_* vectors, and moved err_bad_version
to version 3; the capture_plan type added capture_plan_* and err_plan_*, leaving every
earlier vector's bytes as they were):
    .venv/bin/python tests/vectors/generate.py
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
from patterntrack import wire as w

OUT = Path(__file__).resolve().parent
KEY = bytes(range(32))
MODULE = 0x0000_5054_0000_0001  # a module id
COUNTER = 1_000_001


def fix_crcs(b: bytearray) -> bytes:
    struct.pack_into("<H", b, 16, w.crc16_ccitt(bytes(b[:16])))
    struct.pack_into("<I", b, len(b) - 4, w.crc32c(bytes(b[:-4])))
    return bytes(b)


def device_info() -> w.DeviceInfo:
    d = w.DeviceInfo()
    d.fw_major, d.fw_minor, d.fw_patch = 0, 1, 0
    d.camera_model = "ov9281-940nm"
    d.width_px, d.height_px = 640, 360
    d.fx, d.fy, d.cx, d.cy = 468.4, 468.4, 319.5, 179.5
    d.dist = [-0.05, 0.012, 0.0, 0.0]
    d.max_dots = 512
    return d


def dot_frame(n: int, seed: int) -> w.DotFrame:
    rng = np.random.default_rng(seed)
    px = np.column_stack([rng.uniform(0, 639.9, n), rng.uniform(0, 359.9, n)])
    pts = np.column_stack(
        [rng.uniform(-1, 1, n), rng.uniform(-0.6, 0.6, n), rng.uniform(0.3, 3, n)]
    )
    q = np.full(n, int(w.DotQuality.LIFTED))
    q[::5] |= int(w.DotQuality.FROM_DEPTH)
    q[::17] = int(w.DotQuality.SATURATED)  # not lifted: point sent as zero
    return w.make_dot_frame(
        MODULE,
        sequence=123456,
        pixels=px,
        points=pts,
        intensity=rng.uniform(10, 20000, n),
        area=rng.integers(1, 140, n),
        quality=q,
        slot=2,
        exposure_start_ns=86_400_123_456_789,
        row_time_ns=29_630,
        exposure_us=750,
        flags=int(w.FrameFlags.PARTIAL),
        width_px=640,
        height_px=360,
    )


def labelled_dot_frame() -> w.DotFrame:
    """Six dots of a rolling-shutter frame in two emission bands (rows 100-130: the
    pulse the lock steered at; rows 240-260: another emitter's), wire version 2."""
    f = dot_frame(6, 4)
    px = f.pixels
    px[:, 1] = [100.0, 112.5, 130.0, 240.25, 251.0, 260.0]
    f.set_dots(px, f.points, f.intensity, f.area.astype(np.int64), f.quality.astype(np.int64))
    label = w.LockLabel()
    label.emitter, label.emission_index = 3, 1234
    label.predicted_start_ns = 86_400_120_000_000
    label.caught, label.locked = True, True
    first, second = w.LockBand(), w.LockBand()
    first.first_row_px, first.last_row_px = 100.0, 130.0
    first.emitter, first.emission_index = 3, 1234
    second.first_row_px, second.last_row_px = 240.25, 260.0
    second.emitter, second.emission_index, second.several = 7, 88, True
    label.bands = [first, second]
    f.lock = label
    return f


def status() -> w.Status:
    s = w.Status()
    s.module_time_ns = 86_401_000_000_000
    s.frames_captured, s.frames_sent, s.frames_dropped, s.auth_rejects = 2700, 2690, 10, 1
    s.frame_rate_hz = 29.97
    s.temperature_c = 48.35
    s.flags = int(w.StatusFlags.SLOT_LOCKED | w.StatusFlags.PAIRED | w.StatusFlags.TIME_SYNCED)
    return s


def config() -> w.Config:
    c = w.Config()
    c.exposure_us, c.frame_rate_hz, c.analog_gain = 600, 30.0, 4.0
    c.max_dots, c.threshold_dn, c.min_area_px, c.max_area_px = 400, 24, 2, 300
    c.status_period_ms, c.flags = 1000, int(w.ConfigFlags.STREAM_ENABLED)
    return c


def plane() -> w.Surface:
    s = w.Surface()
    s.kind, s.surface_id, s.n, s.d = "plane", 17, [0.0, -0.70710678, 0.70710678], 0.9
    return s


def grid() -> w.Surface:
    s = w.Surface()
    s.kind, s.surface_id = "depth_grid", 18
    s.cols, s.rows, s.image_w, s.image_h = 16, 9, 640, 360
    u, v = np.meshgrid(np.arange(16), np.arange(9))
    z = 1.0 + 0.02 * u + 0.05 * v
    z[0, 0] = 0.0  # no depth
    s.depth_m = z.ravel().tolist()
    return s


def schedule() -> w.SlotSchedule:
    s = w.SlotSchedule()
    s.superframe_start_ns, s.slot_duration_ns = 86_400_000_000_000, 33_366_700
    s.slot_owner = [0xA1, 0xB2, 0]
    s.capture_slot = 1
    return s


def own_emitter_skipped() -> w.CapturePlan:
    """Every emitter but track 3 (the module's own phone)."""
    return w.CapturePlan("all_except", [3])


def two_peers_only() -> w.CapturePlan:
    return w.CapturePlan("only", [2, 5])


def valid_vectors() -> list[tuple[str, str, bytes]]:
    signer = w.AuthSigner(KEY, COUNTER)
    return [
        ("device_info", "DeviceInfo of a 640x360 OV9281 module", w.encode(MODULE, device_info())),
        ("dot_frame_empty", "dot frame with no dots", w.encode(MODULE, dot_frame(0, 1))),
        ("dot_frame_3", "dot frame with 3 dots", w.encode(MODULE, dot_frame(3, 2))),
        (
            "dot_frame_144",
            "dot frame with 144 dots (one iPhone phase), 1782 bytes",
            w.encode(MODULE, dot_frame(144, 3)),
        ),
        ("status", "status with temperature", w.encode(MODULE, status())),
        (
            "ack",
            "ack of a config rejected as a replay",
            w.encode(MODULE, w.Ack(w.MsgType.CONFIG, w.Error.AUTH_REPLAY, 999)),
        ),
        (
            "time_sync_request",
            "time sync request",
            w.encode(MODULE, w.TimeSyncRequest(7, 5_000_000_123)),
        ),
        (
            "time_sync_response",
            "time sync response",
            w.encode(
                MODULE,
                w.answer_time_sync(
                    w.TimeSyncRequest(7, 5_000_000_123), 86_400_500_000_000, 86_400_500_020_000
                ),
            ),
        ),
        (
            "config_signed",
            "config, authenticated (counter 1000001)",
            signer.encode(MODULE, config()),
        ),
        ("surface_plane_signed", "plane surface, authenticated", signer.encode(MODULE, plane())),
        ("surface_grid_signed", "16x9 depth grid, authenticated", signer.encode(MODULE, grid())),
        (
            "slot_schedule_signed",
            "3-slot schedule, authenticated",
            signer.encode(MODULE, schedule()),
        ),
        (
            "dot_frame_labelled",
            "dot frame with a lock label: 6 dots, 2 bands (version 2)",
            w.encode(MODULE, labelled_dot_frame()),
        ),
        (
            "capture_plan_signed",
            "capture plan: every emitter but track 3, authenticated",
            signer.encode(MODULE, own_emitter_skipped()),
        ),
        (
            "capture_plan_only",
            "capture plan: only tracks 2 and 5 (unsigned: the module refuses it)",
            w.encode(MODULE, two_peers_only()),
        ),
    ]


def invalid_vectors(base: bytes) -> list[tuple[str, str, bytes, str]]:
    b = bytearray(base)
    out = []
    c = bytearray(b)
    c[-5] ^= 0x01
    out.append(("err_bad_crc", "one payload bit flipped", bytes(c), "bad_crc"))
    c = bytearray(b)
    c[9] ^= 0x80
    out.append(("err_bad_header_crc", "module id bit flipped", bytes(c), "bad_header_crc"))
    out.append(("err_truncated", "last 10 bytes missing", bytes(b[:-10]), "truncated"))
    out.append(("err_trailing", "one extra byte", bytes(b) + b"\x00", "too_large"))
    c = bytearray(b)
    c[0] = ord("X")
    out.append(("err_bad_magic", "magic is XT", bytes(c), "bad_magic"))
    c = bytearray(b)
    c[2] = 3
    out.append(("err_bad_version", "version 3 with valid CRCs", fix_crcs(c), "bad_version"))
    c = bytearray(b)
    c[2] = 2
    out.append(("err_lock_missing", "version 2 without a lock label", fix_crcs(c), "bad_length"))
    c = bytearray(b)
    c[3] = 0x7E
    out.append(("err_unknown_type", "type 0x7e with valid CRCs", fix_crcs(c), "unknown_type"))
    c = bytearray(b)
    struct.pack_into("<H", c, 18 + 28, 4)
    out.append(("err_bad_count", "dot count 4 but 3 dots, valid CRCs", fix_crcs(c), "bad_length"))
    c = bytearray(b)
    c[18 + 5] = 1
    out.append(("err_reserved", "reserved byte set, valid CRCs", fix_crcs(c), "bad_field"))
    c = bytearray(b)
    struct.pack_into("<H", c, 6, 0xFFFF)
    out.append(("err_oversize", "payload length 65535, valid CRCs", fix_crcs(c), "too_large"))
    return out


def invalid_label_vectors(base: bytes) -> list[tuple[str, str, bytes, str]]:
    """Malformed lock labels, from dot_frame_labelled: 6 dots, label at payload byte 104."""
    label = 18 + 32 + 6 * 12
    band1 = label + 24 + 20
    out = []

    def patched(offset: int, fmt: str, value: int) -> bytes:
        c = bytearray(base)
        struct.pack_into(fmt, c, offset, value)
        return fix_crcs(c)

    out.append(("err_lock_flags", "lock flag bit 2 set", patched(label, "<B", 0x07), "bad_field"))
    out.append(
        (
            "err_lock_locked_not_caught",
            "locked without caught",
            patched(label, "<B", 2),
            "bad_field",
        )
    )
    c = bytearray(base)
    struct.pack_into("<BBHIqq", c, label, 0, 2, 0, 0, 1234, 0)
    out.append(("err_lock_unsteered", "no emitter but an emission index", fix_crcs(c), "bad_field"))
    out.append(
        (
            "err_lock_band_count",
            "3 bands announced, 2 sent",
            patched(label + 1, "<B", 3),
            "bad_length",
        )
    )
    out.append(
        (
            "err_lock_band_count_max",
            "33 bands announced (most 32)",
            patched(label + 1, "<B", 33),
            "bad_field",
        )
    )
    out.append(
        (
            "err_lock_band_order",
            "2nd band starts inside the 1st",
            patched(band1, "<H", 120 * 32),
            "bad_field",
        )
    )
    out.append(
        (
            "err_lock_band_rows",
            "band's last row above its first",
            patched(band1 + 2, "<H", 200 * 32),
            "bad_field",
        )
    )
    out.append(
        ("err_lock_band_flags", "band flag bit 1 set", patched(band1 + 4, "<B", 3), "bad_field")
    )
    c = bytearray(base)
    c[2] = 1
    out.append(("err_lock_version1", "label sent as version 1", fix_crcs(c), "bad_length"))
    return out


def invalid_plan_vectors(base: bytes) -> list[tuple[str, str, bytes, str]]:
    """Malformed capture plans, from capture_plan_only: mode 1, tracks 2 and 5."""
    payload = 18
    out = []

    def patched(offset: int, fmt: str, value: int) -> bytes:
        c = bytearray(base)
        struct.pack_into(fmt, c, payload + offset, value)
        return fix_crcs(c)

    out.append(("err_plan_mode", "mode 2", patched(0, "<B", 2), "bad_field"))
    out.append(("err_plan_reserved", "reserved u16 set", patched(2, "<H", 1), "bad_field"))
    out.append(("err_plan_count", "3 tracks announced, 2 sent", patched(1, "<B", 3), "bad_length"))
    out.append(
        ("err_plan_count_max", "33 tracks announced (most 32)", patched(1, "<B", 33), "bad_field")
    )
    out.append(("err_plan_zero_track", "track id 0", patched(8, "<I", 0), "bad_field"))
    out.append(("err_plan_repeat", "track 2 listed twice", patched(8, "<I", 2), "bad_field"))
    return out


def stream_vector(msgs: list[bytes]) -> tuple[bytes, list[str]]:
    rng = np.random.default_rng(9)
    s = bytearray()
    names = []
    for i, m in enumerate(msgs):
        s += rng.integers(0, 256, 40, dtype=np.uint8).tobytes() + b"PT\x01"
        if i == 1:
            bad = bytearray(m)
            bad[len(bad) // 2] ^= 0x04  # corrupted: skipped
            s += bad
        else:
            s += m
            names.append(w.type_name(w.decode(m).type))
    return bytes(s), names


def main() -> None:
    for p in list(OUT.glob("*.bin")) + list(OUT.glob("*.json")):
        p.unlink()
    rows = []

    def write(name: str, data: bytes, desc: dict) -> None:
        (OUT / f"{name}.bin").write_bytes(data)
        (OUT / f"{name}.json").write_text(json.dumps(desc, indent=1) + "\n")
        rows.append((name, len(data), desc["description"], desc.get("error", "-")))

    valid = valid_vectors()
    for name, text, data in valid:
        m = w.decode(data)
        write(
            name,
            data,
            {
                "description": text,
                "stream": False,
                "error": "ok",
                "type": w.type_name(m.type),
                "module_id": m.module_id,
                "auth_counter": m.auth_counter,
                "auth_key_hex": KEY.hex() if m.authenticated else None,
                "fields": w.to_dict(m.payload),
            },
        )
    base = dict((n, d) for n, _, d in valid)["dot_frame_3"]
    for name, text, data, err in invalid_vectors(base):
        assert w.error_name(w.try_decode(data)[0]) == err, name
        write(
            name, data, {"description": text + " (from dot_frame_3)", "stream": False, "error": err}
        )
    labelled = dict((n, d) for n, _, d in valid)["dot_frame_labelled"]
    for name, text, data, err in invalid_label_vectors(labelled):
        assert w.error_name(w.try_decode(data)[0]) == err, name
        write(
            name,
            data,
            {"description": text + " (from dot_frame_labelled)", "stream": False, "error": err},
        )
    plan = dict((n, d) for n, _, d in valid)["capture_plan_only"]
    for name, text, data, err in invalid_plan_vectors(plan):
        assert w.error_name(w.try_decode(data)[0]) == err, name
        write(
            name,
            data,
            {"description": text + " (from capture_plan_only)", "stream": False, "error": err},
        )
    empty_only = bytearray(w.encode(MODULE, w.CapturePlan("all_except", [])))
    empty_only[18] = 1
    write(
        "err_plan_only_none",
        fix_crcs(empty_only),
        {
            "description": "capture plan: only the listed, none listed",
            "stream": False,
            "error": "bad_field",
        },
    )
    status_v2 = bytearray(w.encode(MODULE, status()))
    status_v2[2] = 2
    write(
        "err_status_version2",
        fix_crcs(status_v2),
        {
            "description": "status sent as version 2 (only dot_frame has a version 2)",
            "stream": False,
            "error": "bad_version",
        },
    )
    data, names = stream_vector([d for n, _, d in valid if not n.endswith("signed")][:6])
    write(
        "stream_garbage",
        data,
        {
            "description": "stream: 6 messages, garbage and false syncs between, 2nd corrupted",
            "stream": True,
            "messages": names,
        },
    )

    lines = [
        "# Wire protocol test vectors",
        "",
        "Written by `generate.py` (see its docstring); the bytes are pinned. Each `<name>.bin`",
        "has a `<name>.json`: `error` is what decoding must give (`ok` or an error name);",
        "for valid ones `type`, `module_id`, `auth_counter` (null if unauthenticated),",
        "`auth_key_hex` (key of the HMAC tag) and `fields`, the decoded values (SI units, the",
        "Python `wire.to_dict` form). Valid vectors must re-encode to the same bytes. A",
        "`stream` vector is a byte stream: `messages` lists what a deframer must find.",
        "Layouts: sdk/wire/PROTOCOL.md.",
        "",
        "| Vector | Bytes | Content | Decode |",
        "|---|---|---|---|",
    ]
    lines += [f"| {n}.bin | {s} | {d} | {e} |" for n, s, d, e in rows]
    (OUT / "README.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
