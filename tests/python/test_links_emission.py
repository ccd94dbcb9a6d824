"""`patterntrack.links.emission_dots`: which dots of a labelled dot frame one pose may
use, and the timing label that goes with them."""

from __future__ import annotations

import numpy as np
import pytest
from patterntrack import wire
from patterntrack.links import emission_dots


def band(first: float, last: float, emitter: int = 0, index: int = 0, several: bool = False):
    b = wire.LockBand()
    b.first_row_px, b.last_row_px = first, last
    b.emitter, b.emission_index, b.several = emitter, index, several
    return b


def label(bands, emitter=0, index=0, caught=False, locked=False) -> wire.LockLabel:
    lab = wire.LockLabel()
    lab.emitter, lab.emission_index = emitter, index
    lab.caught, lab.locked = caught, locked
    lab.bands = bands
    return lab


def test_unlabelled_frame_keeps_every_dot_without_timing():
    sel = emission_dots(None, [-1, -1, -1])
    assert sel.keep.tolist() == [True, True, True]
    assert sel.emitter is None and sel.timing is None and sel.left_out == 0


def test_caught_emission_keeps_its_bands_only_and_gives_the_timing():
    # Band 0 and 2 are one emission split at a sparse gap; band 1 is another phone.
    lab = label([band(10, 40, 5, 901), band(60, 70, 8, 3), band(90, 120, 5, 901)], 5, 901, True)
    sel = emission_dots(lab, [0, 0, 1, 1, 1, 2, -1])
    assert sel.keep.tolist() == [True, True, False, False, False, True, False]
    assert sel.timing == (5, 901) and sel.emitter == 5 and sel.emission_index == 901
    assert sel.left_out == 4 and sel.why == ""


def test_a_neighbouring_pulse_of_the_same_emitter_is_another_emission():
    lab = label([band(10, 40, 5, 901), band(60, 90, 5, 902)], 5, 902, caught=True, locked=True)
    sel = emission_dots(lab, [0, 0, 0, 1, 1])
    assert sel.keep.tolist() == [False, False, False, True, True]
    assert sel.timing == (5, 902)


def test_caught_in_a_band_of_several_emissions_feeds_nothing():
    lab = label([band(10, 200, 5, 901, several=True), band(250, 260, 8, 3)], 5, 901, True)
    sel = emission_dots(lab, [0, 0, 0, 1])
    assert not sel.keep.any() and sel.left_out == 4
    assert sel.timing is None and "several" in sel.why


def test_not_caught_takes_the_biggest_named_single_emission_without_timing():
    # Steered at emitter 5 but missed it; bands: unexplained, emitter 8 (2 dots), a
    # several band (4 dots), emitter 9 (3 dots).
    lab = label(
        [band(0, 5), band(10, 20, 8, 3), band(30, 90, 9, 40, several=True), band(100, 110, 9, 41)],
        5,
        900,
    )
    sel = emission_dots(lab, [0, 1, 1, 2, 2, 2, 2, 3, 3, 3])
    assert sel.keep.tolist() == [False] * 7 + [True] * 3
    assert (sel.emitter, sel.emission_index, sel.timing) == (9, 41, None)
    assert sel.left_out == 7


def test_sweeping_frame_with_no_tracked_emitter_feeds_nothing():
    sel = emission_dots(label([band(0, 50)]), [0, 0, 0])
    assert not sel.keep.any() and sel.left_out == 3 and "no tracked emitter" in sel.why


def test_band_index_outside_the_label_is_a_clear_error():
    with pytest.raises(ValueError, match="band index"):
        emission_dots(label([band(0, 5, 1, 1)]), [0, 1])


def test_frame_from_the_wire_selects_by_row():
    lab = label([band(20, 40, 5, 901), band(300, 301, 8, 3, several=True)], 5, 901, True, True)
    px = np.column_stack([np.linspace(10, 600, 6), [20, 31.5, 40, 300, 301, 180]])
    f = wire.decode(wire.encode(9, wire.make_dot_frame(9, 1, px, lock=lab))).payload
    sel = emission_dots(f.lock, f.dot_bands)
    assert sel.keep.tolist() == [True, True, True, False, False, False]
    assert sel.timing == (5, 901) and sel.left_out == 3


def test_label_the_tracker_cannot_take_keeps_the_dots_without_timing():
    lab = label([band(10, 40, 5, -3)], 5, -3, caught=True)
    sel = emission_dots(lab, [0, 0])
    assert sel.keep.all() and sel.timing is None and sel.emission_index == -3
    big = 2**31
    sel = emission_dots(label([band(10, 40, big, 7)], big, 7, caught=True), [0])
    assert sel.keep.all() and sel.timing is None and sel.emitter == big
