"""The independent robustness bench (patterntrack.robustness): reserved seeds are
guarded, scenes are deterministic and their truth is consistent, and a short run
yields figures."""

from __future__ import annotations

import numpy as np
import patterntrack as pt
import pytest
from patterntrack.robustness import bench, observe, scene, seeds, surfaces


@pytest.fixture(scope="module")
def model():
    # One emission phase, as the bench's scenes show (see patterntrack bench --independent).
    lattice = pt.PatternModel.builtin("iphone-lidar")
    return lattice.select(lattice.default_phase)


def test_reserved_seeds_are_refused_outside_reporting_runs(model):
    with pytest.raises(seeds.ReservedSeedError, match="reserved for reporting"):
        seeds.check_seed(1000, report=False)
    with pytest.raises(seeds.ReservedSeedError):
        next(bench.single_frames(model, 1500, False, 1, 12))
    with pytest.raises(seeds.ReservedSeedError):
        next(bench.tracked_sequence(model, 1999, False, 0, 1))
    with pytest.raises(ValueError, match="reporting run uses a reserved seed"):
        seeds.check_seed(7, report=True)
    with pytest.raises(ValueError, match="no option overrides"):
        bench.run_bench(model, 1000, report=True, frames=1, sequences=0, options={"max_rms": 0.3})
    assert seeds.check_seed(999, report=False) == 999
    assert seeds.check_seed(2000, report=False) == 2000


def test_cli_refuses_reserved_seed_without_report(capsys):
    from patterntrack_cli import cli

    assert cli.main(["bench", "--independent", "--seed", "1234", "--scenes", "1"]) != 0
    assert "reserved" in capsys.readouterr().err


def _frame(model, k):
    rng = np.random.default_rng([5, 0, k])
    sc = scene.draw_scene(rng, len(model))
    fr = observe.observe(
        sc,
        model.rays,
        sc.R_world_viewer,
        sc.t_world_viewer,
        sc.R_world_projector,
        sc.t_world_projector,
        rng,
        {},
    )
    return sc, fr


def test_scenes_are_deterministic_and_truth_is_consistent(model):
    checked = 0
    for k in range(40):
        sc, fr = _frame(model, k)
        _, again = _frame(model, k)
        assert np.array_equal(fr.points, again.points) and np.array_equal(fr.ids, again.ids)
        dots = fr.ids >= 0
        assert dots.sum() == fr.dots
        if fr.dots < 12:
            continue
        # Each dot seen from the projector (truth) lies along its model ray, to within
        # the depth noise seen across the projector's view and the ray error.
        q = (fr.points[dots] - fr.t_viewer_projector) @ fr.R_viewer_projector
        bearing = q / np.linalg.norm(q, axis=1, keepdims=True)
        cosang = (bearing * model.rays[fr.ids[dots]]).sum(axis=1)
        ang = np.arccos(np.clip(cosang, -1, 1))
        assert np.median(ang) < 0.01, (k, sc.describe())
        checked += 1
    assert checked >= 20


def test_layouts_cast_onto_their_surfaces():
    lay = surfaces.corner(0.5, 0.5, 0.2)
    o = np.array([0.0, -1.0, 1.0])
    dirs = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    dist, idx = lay.cast(o, dirs)
    assert idx.tolist() == [0, 1, -1]
    assert np.allclose(dist[:2], [1.0, 1.2])
    step = surfaces.table_edge(0.5, 0.5, 0.0, 0.7)
    dist, idx = step.cast(np.array([0.0, 0.5, 1.0]), np.array([[0.0, 0.0, -1.0]]))
    assert idx[0] == 2 and np.isclose(dist[0], 1.7)  # past the edge: the floor below


def test_a_short_run_gives_figures(model):
    res = bench.run_bench(model, 3, frames=30, sequences=1, sequence_frames=15)
    one, trk = res["single_frame"], res["tracked"]
    assert one["frames"] > 10 and trk["frames"] > 5
    for f in (one, trk):
        total = f["right_pct"] + f["wrong_pct"] + f["no_pose_pct"]
        assert abs(total - 100.0) < 1e-9
    assert one["right_pct"] > 50.0  # the SDK works on these scenes at all
    lines = []
    bench.print_figures(res, lines.append)
    assert any("single frame" in s for s in lines)
