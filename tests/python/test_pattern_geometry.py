"""The parametric lattice geometry: published layout, minigrid turns, ray corrections, phases."""

import numpy as np
import pytest
from patterntrack import pattern_geometry as pg


def test_published_geometry_follows_the_published_formula():
    g = pg.LatticeGeometry()
    idx = pg.lattice_index()
    mx, my, r, c = idx.T
    x = -1.65 + 4.26 * mx + c + 0.5 * (r % 2 == 0)
    y = (-4.0 + 8.3 * my + 0.5 * r) * 0.62
    np.testing.assert_allclose(g.plane(), np.column_stack([x, y]), atol=1e-12)
    rays = g.rays()
    np.testing.assert_allclose(rays[:, :2], 0.0635 * np.column_stack([x, y]), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(rays, axis=1), 1.0, atol=1e-12)


def test_lattice_order_is_my_mx_row_col():
    idx = pg.lattice_index()
    assert idx.shape == (576, 4)
    assert tuple(idx[0]) == (-1, -1, 0, 0) and tuple(idx[1]) == (-1, -1, 0, 1)
    assert tuple(idx[64]) == (0, -1, 0, 0) and tuple(idx[-1]) == (1, 1, 15, 3)


def test_turn_rotates_one_minigrid_about_its_centre():
    turns = [0.0] * 9
    turns[4] = 0.01  # the middle minigrid
    base, turned = pg.LatticeGeometry(), pg.LatticeGeometry(turns_rad=tuple(turns))
    a, b = base.plane(), turned.plane()
    mid = pg.minigrid_slot(*pg.lattice_index()[:, :2].T) == 4
    np.testing.assert_allclose(a[~mid], b[~mid], atol=1e-12)
    np.testing.assert_allclose(a[mid].mean(axis=0), b[mid].mean(axis=0), atol=1e-12)
    da, db = a[mid] - a[mid].mean(axis=0), b[mid] - b[mid].mean(axis=0)
    ang = np.arctan2(da[:, 0] * db[:, 1] - da[:, 1] * db[:, 0], (da * db).sum(axis=1))
    np.testing.assert_allclose(ang, 0.01, atol=1e-12)  # +x towards +y


def test_steps_move_outer_minigrids_only():
    a = pg.LatticeGeometry().plane()
    b = pg.LatticeGeometry(step_x=4.20).plane()
    mx = pg.lattice_index()[:, 0]
    np.testing.assert_allclose(b[:, 0] - a[:, 0], -0.06 * mx, atol=1e-12)
    np.testing.assert_allclose(b[:, 1], a[:, 1], atol=1e-12)


def test_corrections_turn_rays_by_their_size_and_invert():
    rng = np.random.default_rng(3)
    rays = pg.LatticeGeometry().rays()
    d = rng.normal(0, 2.0, (len(rays), 2))
    moved = pg.apply_corrections(rays, d)
    np.testing.assert_allclose(np.linalg.norm(moved, axis=1), 1.0, atol=1e-12)
    ang = np.arccos(np.clip((moved * rays).sum(axis=1), -1, 1)) * 1e3
    np.testing.assert_allclose(ang, np.linalg.norm(d, axis=1), rtol=1e-6)
    np.testing.assert_allclose(pg.tangent_offsets_mrad(moved, rays), d, atol=1e-7)
    assert pg.angular_rms_mrad(moved, rays) == pytest.approx(
        np.sqrt((d**2).sum(1).mean()), rel=1e-6
    )


def test_tangent_basis_at_the_axis_is_x_and_y():
    ex, ey = pg.tangent_basis(np.array([[0.0, 0.0, 1.0]]))
    np.testing.assert_allclose(ex, [[1, 0, 0]], atol=1e-15)
    np.testing.assert_allclose(ey, [[0, 1, 0]], atol=1e-15)


def test_four_phases_and_all():
    phases = pg.phase_entries()
    assert [p["name"] for p in phases] == [
        "rows-0-4-8-12",
        "rows-1-5-9-13",
        "rows-2-6-10-14",
        "rows-3-7-11-15",
        "all",
    ]
    idx = pg.lattice_index()
    seen = []
    for k, p in enumerate(phases[:4]):
        assert p["index"] == k and p["rows"] == [k, k + 4, k + 8, k + 12]
        ids = np.array(p["lattice_ids"])
        assert len(ids) == 144 and np.all(idx[ids, 2] % 4 == k)
        assert len(p["squares"]) == 81
        seen += list(ids)
    assert sorted(seen) == list(range(576))
    assert phases[4]["index"] is None and phases[4]["lattice_ids"] == list(range(576))
    # "all" squares are the phases' squares in lattice ids
    union = {
        tuple(phases[k]["lattice_ids"][i] for i in s)
        for k in range(4)
        for s in phases[k]["squares"]
    }
    assert {tuple(s) for s in phases[4]["squares"]} == union and len(union) == 324


def test_model_file_carries_phase_and_corrections():
    corr = np.zeros((576, 2))
    corr[10] = (1.0, -0.5)
    j = pg.build_model_file(
        pg.LatticeGeometry(),
        name="t",
        description="",
        provenance={},
        parameters={},
        corrections_mrad=corr,
    )
    assert j["format"] == "patterntrack-pattern/2"
    assert [d["phase"] for d in j["lattice"][:8]] == [0, 0, 0, 0, 1, 1, 1, 1]
    assert j["lattice"][10]["correction_mrad"] == [1.0, -0.5]
    base = pg.LatticeGeometry().rays()
    ang = np.arccos(np.clip(np.dot(j["lattice"][10]["ray"], base[10]), -1, 1)) * 1e3
    assert ang == pytest.approx(np.hypot(1.0, 0.5), rel=1e-5)
    assert j["lattice"][11]["ray"] == pytest.approx(base[11].tolist(), abs=1e-14)


def test_turns_need_nine_values():
    with pytest.raises(ValueError, match="9 values"):
        pg.LatticeGeometry(turns_rad=(0.0, 0.0))
