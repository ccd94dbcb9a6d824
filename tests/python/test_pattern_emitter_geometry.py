"""sim.emitter_geometry.real_emitter_rays: an emitter that differs from the model by
the asked structured and random RMS, in the model's dot order."""

import numpy as np
import patterntrack as pt
import pytest
from patterntrack import pattern_geometry as pg
from patterntrack.sim.emitter_geometry import real_emitter_rays


@pytest.mark.parametrize("phase", ["all", "rows-2-6-10-14"])
@pytest.mark.parametrize("structured, random", [(1.5, 0.5), (1.5, 0.0), (0.0, 0.5), (3.0, 1.0)])
def test_rms_figures_hold(phase, structured, random):
    model = pt.PatternModel.builtin("iphone-lidar", phase)
    rms = []
    for seed in range(5):
        rays = real_emitter_rays(model, np.random.default_rng(seed), structured, random)
        assert rays.shape == (len(model), 3)
        np.testing.assert_allclose(np.linalg.norm(rays, axis=1), 1.0, atol=1e-12)
        rms.append(pg.angular_rms_mrad(rays, model.rays))
    expected = np.hypot(structured, random)
    assert np.median(rms) == pytest.approx(expected, rel=0.08)


def test_structured_part_is_smooth_within_a_minigrid():
    """The structured field moves the dots of a minigrid together (gap shift + turn);
    the random part does not: neighbours' offsets correlate only in the first."""
    model = pt.PatternModel.builtin("iphone-lidar", "all")
    rng = np.random.default_rng(2)
    for structured, random, correlated in ((1.5, 0.0, True), (0.0, 1.5, False)):
        rays = real_emitter_rays(model, rng, structured, random)
        d = pg.tangent_offsets_mrad(rays, model.rays)
        same_row = model.grid_index[:-1, 4] != 3  # lattice order: col is fastest
        same_row_next_col = (d[1:] - d[:-1])[same_row]
        ratio = np.sqrt((same_row_next_col**2).sum(1).mean()) / np.sqrt((d**2).sum(1).mean())
        assert (ratio < 0.5) == correlated


def test_same_rng_same_emitter_and_order_is_kept():
    full = pt.PatternModel.builtin("iphone-lidar", "all")
    phase = pt.PatternModel.builtin("iphone-lidar", "rows-1-5-9-13")
    a = real_emitter_rays(full, np.random.default_rng(9), 1.5, 0.0)
    b = real_emitter_rays(full, np.random.default_rng(9), 1.5, 0.0)
    np.testing.assert_array_equal(a, b)
    # the structured field of a phase follows its dots' lattice ids
    p = real_emitter_rays(phase, np.random.default_rng(9), 1.5, 0.0)
    da = pg.tangent_offsets_mrad(a[phase.grid_index[:, 0]], full.rays[phase.grid_index[:, 0]])
    dp = pg.tangent_offsets_mrad(p, phase.rays)
    cos = (da * dp).sum() / np.sqrt((da**2).sum() * (dp**2).sum())
    assert cos > 0.99


def test_negative_rms_is_refused():
    with pytest.raises(ValueError):
        real_emitter_rays(pt.PatternModel.builtin("iphone-lidar"), np.random.default_rng(0), -1.0)
