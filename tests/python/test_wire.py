"""Wire codec through the Python binding: vectors, every message type, errors, framing,
HID fragments, authentication and time sync math."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest
from patterntrack import wire

VECTORS = Path(__file__).resolve().parents[1] / "vectors"


def vector_names() -> list[str]:
    return sorted(p.stem for p in VECTORS.glob("*.bin"))


def fix_crcs(b: bytearray) -> bytes:
    struct.pack_into("<H", b, 16, wire.crc16_ccitt(bytes(b[:16])))
    struct.pack_into("<I", b, len(b) - 4, wire.crc32c(bytes(b[:-4])))
    return bytes(b)


def test_there_are_vectors():
    names = vector_names()
    assert len(names) >= 20
    assert "dot_frame_144" in names


@pytest.mark.parametrize("name", vector_names())
def test_vector_decodes_to_its_description_and_reencodes(name):
    data = (VECTORS / f"{name}.bin").read_bytes()
    desc = json.loads((VECTORS / f"{name}.json").read_text())
    if desc["stream"]:
        d = wire.Deframer()
        found = []
        for m in d.feed(data):
            err, msg = wire.try_decode(m)
            found.append(wire.type_name(msg.type) if msg else wire.error_name(err))
        assert found == desc["messages"]
        assert d.crc_errors >= 1
        return
    err, msg = wire.try_decode(data)
    assert wire.error_name(err) == desc["error"]
    if msg is None:
        with pytest.raises(wire.WireError) as e:
            wire.decode(data)
        assert e.value.code == err
        return
    assert wire.type_name(msg.type) == desc["type"]
    assert msg.module_id == desc["module_id"]
    assert msg.auth_counter == desc["auth_counter"]
    assert wire.to_dict(msg.payload) == desc["fields"]
    # Rebuilt from the description alone, the payload encodes to the pinned bytes.
    payload = wire.from_dict(desc["type"], desc["fields"])
    if msg.authenticated:
        key = bytes.fromhex(desc["auth_key_hex"])
        again = wire.AuthSigner(key, msg.auth_counter).encode(msg.module_id, payload)
        v = wire.AuthVerifier(key, msg.module_id, msg.auth_counter - 1)
        assert v.verify(data) == wire.Error.OK
    else:
        again = wire.encode(msg.module_id, payload)
    assert again == data


def test_dot_frame_arrays_sizes_and_bandwidth():
    rng = np.random.default_rng(0)
    n = 144
    f = wire.make_dot_frame(
        42,
        7,
        pixels=rng.uniform(0, 639, (n, 2)),
        points=rng.uniform(-1, 1, (n, 3)) + [0, 0, 2],
        intensity=rng.uniform(0, 3000, n),
        area=rng.integers(1, 60, n),
        width_px=640,
        height_px=360,
    )
    b = wire.encode(42, f)
    assert wire.DOT_BYTES == 12
    assert len(b) == wire.dot_frame_message_bytes(144) == 1782 <= 2048
    g = wire.decode(b).payload
    assert g.module_id == 42 and g.sequence == 7 and len(g) == n
    assert g.pixels.shape == (n, 2) and g.pixels.dtype == np.float64
    assert g.points.shape == (n, 3) and g.points.dtype == np.float64
    assert g.intensity.shape == (n,) and g.area.dtype == np.uint16 and g.quality.dtype == np.uint8
    assert np.abs(g.pixels - f.pixels).max() <= 1 / 64 + 1e-6
    assert np.abs(g.points - f.points).max() <= 1 / 8192 + 1e-6
    assert np.all(g.quality == int(wire.DotQuality.LIFTED))
    # Against raw 640x360 8-bit video at 30 FPS.
    assert 640 * 360 * 30 / (len(b) * 30) > 100


def test_make_dot_frame_rejects_bad_shapes():
    with pytest.raises(ValueError, match="points"):
        wire.make_dot_frame(1, 0, pixels=np.zeros((3, 2)), points=np.zeros((2, 3)))
    with pytest.raises(ValueError, match="intensity"):
        wire.make_dot_frame(1, 0, pixels=np.zeros((3, 2)), intensity=np.zeros(4))
    with pytest.raises(ValueError, match="at most"):
        wire.make_dot_frame(1, 0, pixels=np.zeros((wire.MAX_DOTS + 1, 2)))
    with pytest.raises(TypeError, match="no field"):
        wire.make_dot_frame(1, 0, pixels=np.zeros((1, 2)), colour=3)


def test_encode_refuses_values_the_wire_cannot_carry():
    f = wire.make_dot_frame(1, 0, pixels=[[np.nan, 1.0]])
    with pytest.raises(wire.WireError, match="out_of_range") as e:
        wire.encode(1, f)
    assert e.value.code == wire.Error.OUT_OF_RANGE
    assert isinstance(e.value, ValueError)
    s = wire.Surface()
    s.n = [0.0, 0.0, 0.0]
    with pytest.raises(wire.WireError):
        wire.encode(1, s)
    sch = wire.SlotSchedule()
    with pytest.raises(ValueError, match="1 .. 16"):
        sch.slot_owner = list(range(17))


def test_capture_plan_round_trip_and_what_it_refuses():
    plan = wire.CapturePlan("all_except", [3, 9])
    signed = wire.AuthSigner(bytes(32), 10).encode(5, plan)
    msg = wire.decode(signed)
    assert msg.type == wire.MsgType.CAPTURE_PLAN and msg.authenticated
    assert wire.requires_auth(wire.MsgType.CAPTURE_PLAN)
    assert wire.to_dict(msg.payload) == {"mode": "all_except", "emitter_tracks": [3, 9]}
    back = wire.from_dict("capture_plan", {"mode": "only", "emitter_tracks": [4]})
    assert wire.decode(wire.encode(5, back)).payload.emitter_tracks == [4]
    for bad in (
        wire.CapturePlan("all_except", [0]),  # 0 means "sweeping", never a track
        wire.CapturePlan("all_except", [2, 2]),
        wire.CapturePlan("only", []),
        wire.CapturePlan("only", list(range(1, 34))),
    ):
        with pytest.raises(wire.WireError, match="out_of_range"):
            wire.encode(5, bad)
    with pytest.raises(ValueError, match="'all_except' or 'only'"):
        wire.CapturePlan("none_of", [1])


def test_unliftable_point_goes_out_as_not_lifted():
    f = wire.make_dot_frame(1, 0, pixels=[[10, 10], [20, 20]], points=[[9.0, 0, 1], [0, 0, 1]])
    g = wire.decode(wire.encode(1, f)).payload
    assert list(g.quality) == [0, int(wire.DotQuality.LIFTED)]
    assert np.all(g.points[0] == 0)


def test_every_bit_flip_and_truncation_is_an_error_code():
    data = (VECTORS / "config_signed.bin").read_bytes()
    for i in range(len(data) * 8):
        b = bytearray(data)
        b[i // 8] ^= 1 << (i % 8)
        assert wire.try_decode(bytes(b))[0] != wire.Error.OK
    for n in range(len(data)):
        assert wire.try_decode(data[:n])[0] == wire.Error.TRUNCATED


def test_structural_errors_behind_valid_crcs():
    data = bytearray((VECTORS / "status.bin").read_bytes())
    b = bytearray(data)
    b[2] = 9
    assert wire.try_decode(fix_crcs(b))[0] == wire.Error.BAD_VERSION
    b = bytearray(data)
    b[3] = 0x55
    assert wire.try_decode(fix_crcs(b))[0] == wire.Error.UNKNOWN_TYPE
    b = bytearray(data)
    b[6] -= 1
    b = b[:-5] + b[-4:]  # one payload byte fewer, length adjusted: wrong size for status
    assert wire.try_decode(fix_crcs(b))[0] == wire.Error.BAD_LENGTH


def test_deframer_resyncs_and_stays_bounded():
    msgs = [(VECTORS / f"{n}.bin").read_bytes() for n in ("device_info", "dot_frame_144", "ack")]
    stream = b"\x00PT\x01garbage" + msgs[0] + b"PTPTPT" + msgs[1] + bytes(range(256)) + msgs[2]
    d = wire.Deframer()
    got = []
    for i in range(0, len(stream), 5):
        got += d.feed(stream[i : i + 5])
    assert got == msgs
    assert d.skipped_bytes > 0
    d.feed(b"P" * 100_000)
    assert d.buffered <= wire.HEADER_BYTES


def test_hid_fragments_reassemble_on_bytes():
    m = (VECTORS / "dot_frame_144.bin").read_bytes()
    for size, count in ((64, 30), (1024, 2)):
        reports = wire.fragment_hid(m, size)
        assert len(reports) == count and all(len(r) == size for r in reports)
        r = wire.HidReassembler(size)
        results = [r.feed(rep) for rep in reports]
        assert all(e == wire.Error.OK for e, _ in results)
        assert [x for _, x in results if x is not None] == [m]
    r = wire.HidReassembler(64)
    reports = wire.fragment_hid(m, 64)
    r.feed(reports[0])
    assert r.feed(reports[2])[0] == wire.Error.FRAGMENT  # reports[1] lost
    with pytest.raises(wire.WireError):
        wire.fragment_hid(m, 4)


def test_auth_sign_verify_replay_and_tamper():
    key = bytes(range(32))
    signer = wire.AuthSigner(key, 500)
    c = wire.Config()
    c.exposure_us = 900
    m1 = signer.encode(9, c)
    m2 = signer.encode(9, c)
    assert signer.next_counter == 502
    v = wire.AuthVerifier(key, 9)
    assert v.verify(m1) == wire.Error.OK
    assert v.verify(m1) == wire.Error.AUTH_REPLAY
    assert v.verify(m2) == wire.Error.OK
    assert v.last_counter == 501
    assert wire.AuthVerifier(bytes(32), 9).verify(m1) == wire.Error.AUTH_BAD_TAG
    assert wire.AuthVerifier(key, 10).verify(m1) == wire.Error.WRONG_MODULE
    assert wire.AuthVerifier(key, 9).verify(wire.encode(9, c)) == wire.Error.AUTH_MISSING
    b = bytearray(m1)
    b[wire.HEADER_BYTES] ^= 1  # payload changed, CRCs repaired: the tag no longer fits
    assert wire.AuthVerifier(key, 9).verify(fix_crcs(b)) == wire.Error.AUTH_BAD_TAG
    with pytest.raises(ValueError, match="32 bytes"):
        wire.AuthSigner(b"short", 1)
    assert wire.hmac_sha256(key, b"abc") != wire.hmac_sha256(key, b"abd")


def simulated_exchanges(n, drift, offset, up, down, jitter, seed, period=1e9):
    rng = np.random.default_rng(seed)
    h = 5e11
    out = []
    for _ in range(n):
        arrive = h + up + rng.exponential(jitter)
        leave = arrive + 20e3
        back = leave + down + rng.exponential(jitter)
        out.append(
            (
                int(h),
                int(arrive * (1 + drift) + offset),
                int(leave * (1 + drift) + offset),
                int(back),
            )
        )
        h += period
    return out, h


def test_clock_sync_asymmetric_jittery_link():
    drift, offset = -25e-6, -1.5e11
    ex, h_end = simulated_exchanges(80, drift, offset, up=80e3, down=600e3, jitter=300e3, seed=4)
    sync = wire.ClockSync(64)
    for t in ex:
        assert sync.add(*t)
    est = sync.estimate
    assert est.valid and est.samples == 32
    assert abs(est.drift - drift) < 2e-6
    for h in np.linspace(h_end - 60e9, h_end + 3e9, 40):
        module = int(h * (1 + drift) + offset)
        host, err = sync.module_to_host(module)
        assert abs(host - h) <= err
    # Asymmetry (260 us one-way difference) is not observable, but the bound covers it.
    assert est.bound_ns >= (600e3 - 80e3) / 2 * 0.9
    frame = wire.make_dot_frame(1, 0, pixels=np.zeros((0, 2)))
    frame.exposure_start_ns = int(h_end * (1 + drift) + offset)
    frame.row_time_ns = 30_000
    host, err = wire.frame_host_time(frame, sync, row=100)
    assert abs(host - (h_end + 3e6 / (1 + drift))) <= err + 1


def test_clock_sync_needs_an_exchange():
    sync = wire.ClockSync()
    with pytest.raises(ValueError, match="no exchange"):
        sync.module_to_host(0)
    assert not sync.add(10, 0, 0, 5)
