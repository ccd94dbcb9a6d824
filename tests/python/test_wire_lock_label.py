"""The dot frame's lock label (wire version 2) through the Python binding: round trip,
each dot's band, the plain-value form, version 1 frames, and malformed labels."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from patterntrack import wire


def fix_crcs(b: bytearray) -> bytes:
    struct.pack_into("<H", b, 16, wire.crc16_ccitt(bytes(b[:16])))
    struct.pack_into("<I", b, len(b) - 4, wire.crc32c(bytes(b[:-4])))
    return bytes(b)


def band(first: float, last: float, emitter: int = 0, index: int = 0, several: bool = False):
    b = wire.LockBand()
    b.first_row_px, b.last_row_px = first, last
    b.emitter, b.emission_index, b.several = emitter, index, several
    return b


def labelled(rows=(20.0, 31.5, 40.0, 300.0, 301.0, 180.0)) -> wire.DotFrame:
    label = wire.LockLabel()
    label.emitter, label.emission_index = 5, 901
    label.predicted_start_ns = 7_000_123_000
    label.caught = label.locked = True
    label.bands = [band(20.0, 40.0, 5, 901), band(300.0, 301.0, 8, 3, several=True)]
    px = np.column_stack([np.linspace(10, 600, len(rows)), rows])
    return wire.make_dot_frame(9, 44, px, width_px=640, height_px=480, lock=label)


def test_labelled_frame_round_trips_as_version_2():
    data = wire.encode(9, labelled())
    assert data[2] == 2
    assert len(data) == wire.labelled_dot_frame_message_bytes(6, 2)
    f = wire.decode(data).payload
    assert f.lock.emitter == 5 and f.lock.emission_index == 901
    assert f.lock.predicted_start_ns == 7_000_123_000
    assert f.lock.caught and f.lock.locked
    assert [b.emitter for b in f.lock.bands] == [5, 8]
    assert f.lock.bands[1].several and not f.lock.bands[0].several
    # Dots by row: three in the first band, two in the second, one in none.
    assert f.dot_bands.tolist() == [0, 0, 0, 1, 1, -1]
    d = wire.to_dict(f)
    assert d["lock"]["bands"][1] == {
        "first_row_px": 300.0,
        "last_row_px": 301.0,
        "emitter": 8,
        "emission_index": 3,
        "several": True,
    }
    assert wire.encode(9, wire.from_dict("dot_frame", d)) == data


def test_frame_without_label_stays_version_1():
    f = wire.make_dot_frame(9, 1, [[1.0, 2.0]])
    data = wire.encode(9, f)
    assert data[2] == 1 and len(data) == wire.dot_frame_message_bytes(1)
    g = wire.decode(data).payload
    assert g.lock is None
    assert g.dot_bands.tolist() == [-1]
    assert "lock" not in wire.to_dict(g)


@pytest.mark.parametrize(
    ("offset", "value", "error"),
    [
        (0, 0x04, wire.Error.BAD_FIELD),  # unknown lock flag
        (0, 0x02, wire.Error.BAD_FIELD),  # locked but not caught
        (1, 3, wire.Error.BAD_LENGTH),  # more bands announced than sent
        (1, 33, wire.Error.BAD_FIELD),  # more than 32
        (24 + 20 + 4, 0x80, wire.Error.BAD_FIELD),  # unknown band flag
    ],
)
def test_malformed_label_is_a_clear_error(offset, value, error):
    data = bytearray(wire.encode(9, labelled()))
    data[18 + 32 + 6 * 12 + offset] = value
    bad = fix_crcs(data)
    err, msg = wire.try_decode(bad)
    assert err == error and msg is None
    with pytest.raises(wire.WireError, match=wire.error_name(error)) as e:
        wire.decode(bad)
    assert e.value.code == error


def test_label_on_version_1_and_missing_label_on_version_2():
    data = bytearray(wire.encode(9, labelled()))
    data[2] = 1
    assert wire.try_decode(fix_crcs(data))[0] == wire.Error.BAD_LENGTH
    plain = bytearray(wire.encode(9, wire.make_dot_frame(9, 1, [[1.0, 2.0]])))
    plain[2] = 2
    assert wire.try_decode(fix_crcs(plain))[0] == wire.Error.BAD_LENGTH


def test_encoder_refuses_a_label_the_wire_cannot_carry():
    f = labelled()
    label = f.lock
    label.bands = [band(40.0, 20.0)]  # last row above first
    f.lock = label
    with pytest.raises(wire.WireError) as e:
        wire.encode(9, f)
    assert e.value.code == wire.Error.OUT_OF_RANGE
    label.bands = []
    label.emitter = 0  # sweeping, yet caught
    f.lock = label
    with pytest.raises(wire.WireError):
        wire.encode(9, f)


def test_from_dict_names_an_unknown_label_field():
    d = wire.to_dict(labelled())
    d["lock"]["phase"] = 2
    with pytest.raises(ValueError, match="phase"):
        wire.from_dict("dot_frame", d)
