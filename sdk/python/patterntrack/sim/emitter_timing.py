"""When the peer's emitter lights which phase: the timing model of a free-running
LiDAR emitter, and what one exposure of the viewer's camera integrates of it.

The lattice is shown in ``phase_count`` phases (four for the iPhone: rows r mod 4
of every minigrid). The emitter free-runs on a cycle of ``cycle_hz`` (~60 Hz is
published); every emission lights one phase, in the fixed rotation ``order``:
- ``phases_per_cycle = 1``: one emission per cycle, the next phase each cycle;
- ``phases_per_cycle = 4``: the four phases in quick succession each cycle,
  ``burst_spacing_s`` apart.
Which of the two the real emitter does is not published: both are parameters.
Each emission is a pulse of ``pulse_s``; phase k's dots are ``brightness[k]``
times as bright as a reference (the real photos show unequal brightness).

An exposure of [start, start + exposure_s] integrates every pulse it overlaps,
in proportion to the overlap: ``weights()`` gives, per phase, the energy the
exposure holds in units of one full pulse of brightness 1. The timing label a
module would attach is the emission index of the brightest emission held
(``label()``). Every figure from this model is a simulator figure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class EmitterTiming:
    cycle_hz: float = 60.0
    phases_per_cycle: int = 1
    order: tuple[int, ...] = (0, 1, 2, 3)
    pulse_s: float = 2e-3
    burst_spacing_s: float = 3e-3
    start_s: float = 0.0  # emitter clock: time of emission 0
    brightness: tuple[float, ...] = field(default=(1.0, 1.0, 1.0, 1.0))

    def __post_init__(self) -> None:
        if not self.cycle_hz > 0:
            raise ValueError(f"cycle_hz must be > 0, got {self.cycle_hz}")
        if self.phases_per_cycle not in (1, len(self.order)):
            raise ValueError(
                f"phases_per_cycle must be 1 or {len(self.order)}, got {self.phases_per_cycle}"
            )
        if sorted(self.order) != list(range(len(self.order))):
            raise ValueError(f"order must be a permutation of 0..{len(self.order) - 1}")
        if len(self.brightness) != len(self.order) or min(self.brightness) < 0:
            raise ValueError("brightness needs one value >= 0 per phase")
        if not 0 < self.pulse_s:
            raise ValueError("pulse_s must be > 0")
        if self.phases_per_cycle > 1 and self.burst_spacing_s * self.phases_per_cycle > (
            1.0 / self.cycle_hz
        ):
            raise ValueError("a burst of all phases does not fit in one cycle")

    @property
    def phase_count(self) -> int:
        return len(self.order)

    def emission_start(self, index: int) -> float:
        """Start time (seconds) of emission `index`."""
        cycle, k = divmod(index, self.phases_per_cycle)
        return self.start_s + cycle / self.cycle_hz + k * self.burst_spacing_s

    def emission_phase(self, index: int) -> int:
        return self.order[index % self.phase_count]

    def emissions(self, t0: float, t1: float) -> list[tuple[int, int, float]]:
        """(emission index, phase, start time) of every pulse overlapping [t0, t1]."""
        period = 1.0 / self.cycle_hz
        first = max(0, int(math.floor((t0 - self.start_s - period) * self.cycle_hz)))
        out = []
        index = first * self.phases_per_cycle
        while True:
            s = self.emission_start(index)
            if s > t1:
                break
            if s + self.pulse_s > t0:
                out.append((index, self.emission_phase(index), s))
            index += 1
        return out

    def weights(self, start_s: float, exposure_s: float) -> np.ndarray:
        """(phase_count,) energy per phase in [start, start + exposure]: full pulses
        times brightness."""
        w = np.zeros(self.phase_count)
        for _index, phase, s in self.emissions(start_s, start_s + exposure_s):
            overlap = min(s + self.pulse_s, start_s + exposure_s) - max(s, start_s)
            if overlap > 0:
                w[phase] += self.brightness[phase] * overlap / self.pulse_s
        return w

    def label(self, start_s: float, exposure_s: float) -> int | None:
        """Emission index of the pulse the exposure holds most of (None: no pulse)."""
        best, best_overlap = None, 0.0
        for index, phase, s in self.emissions(start_s, start_s + exposure_s):
            overlap = min(s + self.pulse_s, start_s + exposure_s) - max(s, start_s)
            overlap *= self.brightness[phase]
            if overlap > best_overlap:
                best, best_overlap = index, overlap
        return best


def visible_phases(weights: np.ndarray, min_weight: float = 0.3) -> list[int]:
    """Phases whose dots an exposure shows: those it holds at least `min_weight` of a
    full pulse of (a detection threshold stated in pulses, not pixels)."""
    return [int(k) for k in np.flatnonzero(np.asarray(weights) >= min_weight)]
