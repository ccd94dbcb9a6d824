"""The simulator's emitter timing: one phase per emission in the rotation order,
exposures integrating the pulses they overlap, and the rolling shutter's rows."""

import numpy as np
import pytest
from patterntrack.sim import emitter_timing, render
from patterntrack.sim.emitter_timing import EmitterTiming


def test_one_phase_per_cycle_follows_the_rotation_order():
    t = EmitterTiming(cycle_hz=60.0, order=(0, 2, 1, 3), pulse_s=1e-3)
    shown = []
    for n in range(8):
        w = t.weights(n / 60.0, 1e-3)
        shown.append(int(np.argmax(w)))
        assert w.sum() == pytest.approx(1.0) and np.count_nonzero(w) == 1
    assert shown == [0, 2, 1, 3, 0, 2, 1, 3]


def test_thirty_fps_sees_every_other_phase_of_a_sixty_hz_emitter():
    t = EmitterTiming(cycle_hz=60.0, pulse_s=1e-3)
    phases = [emitter_timing.visible_phases(t.weights(n / 30.0 + 1e-4, 0.5e-3)) for n in range(6)]
    assert phases == [[0], [2], [0], [2], [0], [2]]


def test_long_exposure_integrates_several_phases_with_their_brightness():
    t = EmitterTiming(
        cycle_hz=60.0, phases_per_cycle=4, burst_spacing_s=3e-3, brightness=(1.0, 0.6, 0.3, 0.1)
    )
    w = t.weights(0.0, 12e-3)  # the whole burst
    np.testing.assert_allclose(w, [1.0, 0.6, 0.3, 0.1])
    assert emitter_timing.visible_phases(w) == [0, 1, 2]  # the dimmest below threshold
    half = t.weights(3.5e-3, 1e-3)  # half of phase 1's pulse
    np.testing.assert_allclose(half, [0.0, 0.3, 0.0, 0.0])
    # 1.5 ms of emission 1 at 0.6 outweighs 2 ms of emission 2 at 0.3
    assert t.label(3.5e-3, 5e-3) == 1


def test_emission_index_counts_pulses_not_cycles():
    t = EmitterTiming(phases_per_cycle=4, burst_spacing_s=3e-3, start_s=0.01)
    idx = [i for i, _phase, _s in t.emissions(0.01, 0.01 + 1 / 60 + 1e-3)]
    assert idx[:5] == [0, 1, 2, 3, 4]
    assert [t.emission_phase(i) for i in idx[:5]] == [0, 1, 2, 3, 0]


@pytest.mark.parametrize(
    "kw",
    [
        {"cycle_hz": 0.0},
        {"phases_per_cycle": 3},
        {"order": (0, 1, 1, 3)},
        {"brightness": (1.0, 1.0)},
        {"phases_per_cycle": 4, "burst_spacing_s": 5e-3},
    ],
)
def test_bad_timing_is_refused(kw):
    with pytest.raises(ValueError):
        EmitterTiming(**kw)


def test_rolling_shutter_rows_see_the_pulse_their_window_holds():
    sensor = render.Sensor(exposure_s=2e-3, row_time_s=20e-6)
    t = EmitterTiming(cycle_hz=60.0, pulse_s=1e-3)
    w = render.phase_row_weights(360, sensor, t, frame_start_s=-1.5e-3)
    assert w.shape == (4, 360)
    # Phase 0's pulse [0, 1 ms] is in the first rows' windows, not in the last rows'.
    assert w[0, 0] == pytest.approx(0.5) and w[0, -1] == 0.0
    assert np.all(w[1:] == 0.0)
