"""The dots of one emission in a dot frame, and the timing label a pose tracker takes.

A module locked on to free-running emitters (firmware ``lock.emitters`` ``"free-running"``)
labels every dot frame (wire version 2, ``frame.lock``): the emitter track its exposure was
steered at, that emitter's emission index, whether a band of rows caught the pulse, and
for each band the emitter and emission that lit it (``frame.dot_bands``: each dot's band).
A rolling-shutter frame can hold bands of several emissions or of two phones, and a band
marked ``several`` holds two or more emissions in itself; one pose may use the dots of one
emission only. ``emission_dots`` picks them:

- no label (version 1, a module whose emitters obey the host's slots): every dot;
- steered and caught: the dots of the bands of that emission (emitter track, emission
  index), with that pair as the timing label for ``Tracker.update(..., timing=...)`` (a
  pair it cannot take: the dots without timing); none when only a ``several`` band
  holds it;
- sweeping, or the pulse missed: the dots of the single-emission band group with the most
  dots that a tracked emitter explains, without a timing label; none when no band is named.

Emitter track 0 means "no tracked emitter" on the wire, so a kept emission always has a
track id >= 1 and frames of one module can be kept apart by it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import wire

_MAX_TRACK = 2**31 - 1  # largest emitter track the pose Tracker's timing takes


@dataclass(frozen=True)
class EmissionDots:
    """keep: (N,) bool over the dots given, those of the chosen emission; emitter and
    emission_index: the module's emitter track and emission of those dots (None for an
    unlabelled frame); timing: (emitter track, emission index) when the module caught the
    pulse it steered at, else None; left_out: dots given that are not kept; why: when no
    dot is kept, the reason."""

    keep: np.ndarray
    emitter: int | None
    emission_index: int | None
    timing: tuple[int, int] | None
    left_out: int
    why: str = ""


def emission_dots(lock: wire.LockLabel | None, dot_bands) -> EmissionDots:
    """The dots of one emission among dots whose bands are `dot_bands` ((N,) index into
    ``lock.bands``, -1: in no band), under the frame's lock label `lock` (None: unlabelled)."""
    bands_of = np.asarray(dot_bands, dtype=np.int64).reshape(-1)
    n = len(bands_of)
    if lock is None:
        return EmissionDots(np.ones(n, bool), None, None, None, 0)
    bands = list(lock.bands)
    if bands_of.size and (bands_of.min() < -1 or bands_of.max() >= len(bands)):
        raise ValueError(f"dot_bands: band index outside -1 .. {len(bands) - 1}")

    def dots_of(indices: list[int]) -> np.ndarray:
        return np.isin(bands_of, indices)

    def result(keep: np.ndarray, emitter: int, index: int, timing, why: str = ""):
        return EmissionDots(keep, emitter, index, timing, int(n - keep.sum()), why)

    if lock.emitter > 0 and lock.caught:
        target = (int(lock.emitter), int(lock.emission_index))
        same = [i for i, b in enumerate(bands) if (b.emitter, b.emission_index) == target]
        single = [i for i in same if not bands[i].several]
        keep = dots_of(single)
        if not keep.any():
            why = (
                "the caught emission lies in a band of several emissions"
                if same
                else "no dots in the band of the caught emission"
            )
            return result(keep, target[0], target[1], None, why)
        # The Tracker takes track ids that fit an int32 and emission indices >= 0; the
        # wire allows more (u32, i64), and such a label is kept without its timing.
        usable = target[0] <= _MAX_TRACK and target[1] >= 0
        return result(keep, target[0], target[1], target if usable else None)
    groups: dict[tuple[int, int], list[int]] = {}
    for i, b in enumerate(bands):
        if b.emitter > 0 and not b.several:
            groups.setdefault((int(b.emitter), int(b.emission_index)), []).append(i)
    if not groups:
        return EmissionDots(
            np.zeros(n, bool), None, None, None, n, "no tracked emitter explains a band"
        )
    counts = {key: int(dots_of(idx).sum()) for key, idx in groups.items()}
    best = max(groups, key=lambda key: counts[key])  # the first of equals, in row order
    return result(dots_of(groups[best]), best[0], best[1], None)
