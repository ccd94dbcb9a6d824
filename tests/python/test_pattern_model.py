"""Pattern models through the Python API: shape, phases, geometry, provenance and
refusal of bad files."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import patterntrack as pt
import pytest
from patterntrack import pattern_geometry as pg

EDITED_PHASE = "rows-2-6-10-14"  # the phase the malformed-file tests edit (and load)


@pytest.fixture(scope="module")
def model():
    return pt.PatternModel.builtin("iphone-lidar", "rows-2-6-10-14")


def test_builtin_has_144_unit_rays(model):
    rays = model.rays
    assert rays.shape == (144, 3) and rays.dtype == np.float64
    np.testing.assert_allclose(np.linalg.norm(rays, axis=1), 1.0, atol=1e-12)
    assert np.all(rays[:, 2] > 0)
    assert model.lattice_size == 576


def test_builtin_default_is_the_whole_lattice_in_lattice_order():
    lattice = pt.PatternModel.builtin("iphone-lidar")
    assert lattice.phase == "all" and len(lattice) == 576
    np.testing.assert_array_equal(lattice.grid_index[:, 0], np.arange(576))
    assert lattice.phase_indices == [0, 1, 2, 3] == lattice.lattice_phase_indices
    np.testing.assert_array_equal(lattice.phase_index, lattice.grid_index[:, 3] % 4)
    assert len(lattice.squares) == 4 * 81
    # from_file keeps the file's default phase
    assert pt.PatternModel.from_file(str(pt.data_path("iphone-lidar.json"))).phase == (
        "rows-2-6-10-14"
    )


@pytest.mark.parametrize("k", range(4))
def test_each_phase_is_rows_k_mod_4_and_the_next_phase_is_one_row_down(k):
    lattice = pt.PatternModel.builtin("iphone-lidar")
    phase = lattice.select(lattice.phase_names[k])
    assert len(phase) == 144 and phase.phase_indices == [k]
    assert sorted(set(phase.grid_index[:, 3])) == [k, k + 4, k + 8, k + 12]
    np.testing.assert_array_equal(phase.rays, lattice.rays[phase.grid_index[:, 0]])
    # Squares of every phase have the same shape: 1 column by 2 row pitches, turned with
    # their minigrid (the refit turns every minigrid by a few milliradians).
    sq = phase.squares
    across = phase.plane[sq[:, 1]] - phase.plane[sq[:, 0]]
    down = phase.plane[sq[:, 3]] - phase.plane[sq[:, 0]]
    np.testing.assert_allclose(np.linalg.norm(across, axis=1), 1.0, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(down, axis=1), 1.24, atol=1e-9)
    np.testing.assert_allclose(np.sum(across * down, axis=1), 0.0, atol=1e-9)


def test_format_1_files_still_load(tmp_path):
    j = json.loads(pt.data_path("iphone-lidar.json").read_text())
    j["format"] = "patterntrack-pattern/1"
    for dot in j["lattice"]:
        del dot["phase"]
    j["phases"] = [p for p in j["phases"] if p["name"] == j["default_phase"]]
    old = tmp_path / "old.json"
    old.write_text(json.dumps(j))
    m = pt.PatternModel.from_file(str(old))
    assert len(m) == 144 and m.phase_indices == [] and set(m.phase_index) == {-1}
    with pytest.raises(ValueError, match='no phase named "all"'):
        pt.PatternModel.from_file(str(old), "all")


def test_squares_are_81_with_fixed_winding(model):
    sq = model.squares
    assert sq.shape == (81, 4)
    plane = model.plane
    right = plane[sq[:, 1]] - plane[sq[:, 0]]
    down = plane[sq[:, 3]] - plane[sq[:, 0]]
    # 1 dx by 2 dy; the minigrid turns (a few mrad) tilt them slightly
    np.testing.assert_allclose(np.linalg.norm(right, axis=1), 1.0, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(down, axis=1), 1.24, atol=1e-9)
    assert np.all(np.abs(right[:, 1]) < 0.02) and np.all(np.abs(down[:, 0]) < 0.03)


def test_grid_index_covers_nine_minigrids(model):
    g = model.grid_index
    assert set(map(tuple, g[:, 1:3])) == {(x, y) for x in (-1, 0, 1) for y in (-1, 0, 1)}
    assert sorted(set(g[:, 3])) == [2, 6, 10, 14]


@pytest.mark.parametrize("name", ["iphone-lidar", "iphone-lidar-published"])
def test_every_phase_and_all_load(name):
    path = str(pt.data_path(f"{name}.json"))
    for k in range(4):
        m = pt.PatternModel.from_file(path, pg.phase_name(k))
        assert len(m) == 144 and m.squares.shape == (81, 4)
        assert np.all(m.grid_index[:, 3] % 4 == k)
    full = pt.PatternModel.from_file(path, "all")
    assert len(full) == 576 and full.squares.shape == (324, 4)
    np.testing.assert_array_equal(full.grid_index[:, 0], np.arange(576))


def test_published_model_is_a_named_alternative():
    assert {"iphone-lidar", "iphone-lidar-published"} <= set(pt.builtin_patterns())
    pub = pt.PatternModel.builtin("iphone-lidar-published", "all")
    assert pub.name == "iphone-lidar-published"
    np.testing.assert_allclose(pub.rays, pg.LatticeGeometry().rays(), atol=1e-14)


def test_builtin_is_the_refit_with_provenance_and_sigmas():
    j = json.loads(pt.data_path("iphone-lidar.json").read_text())
    p = j["parameters"]
    for key in ("minigrid_step_x", "minigrid_step_y", "minigrid_turns_mrad"):
        assert p[key]["determined_by"] == "fit" and p[key]["sigma"] is not None
    for key in ("x0", "y0", "sphere_scale", "dy"):
        assert p[key]["determined_by"] == "published" and p[key]["sigma"] is None
    assert "centre offset" in j["provenance"]["cannot_determine"]
    assert len(j["provenance"]["data_used"]) == 2
    # the refit moves the rays by about a milliradian (the issue's ~1.4 mrad RMS)
    fitted = pt.PatternModel.builtin("iphone-lidar", "all").rays
    off = pg.angular_rms_mrad(fitted, pg.LatticeGeometry().rays())
    assert 0.3 < off < 5.0
    # its rays are what its parameters say
    np.testing.assert_allclose(fitted, pg.geometry_from_parameters(p).rays(), atol=1e-14)


def test_unknown_builtin_lists_the_available_ones():
    with pytest.raises(ValueError, match="iphone-lidar-published"):
        pt.PatternModel.builtin("quest-3")


def test_generator_output_matches_shipped_files(tmp_path):
    """The shipped models are exactly what the generator writes (no hand edits)."""
    gen = Path(__file__).resolve().parents[2] / "patterns" / "generate_iphone_lidar.py"
    subprocess.run(
        [sys.executable, str(gen), "--out-dir", str(tmp_path)], check=True, capture_output=True
    )
    for name in ("iphone-lidar", "iphone-lidar-published"):
        written = json.loads((tmp_path / f"{name}.json").read_text())
        assert written == json.loads(pt.data_path(f"{name}.json").read_text()), name


def _phase(j):
    return next(p for p in j["phases"] if p["name"] == EDITED_PHASE)


@pytest.mark.parametrize(
    "edit, message",
    [
        (
            lambda j: j["lattice"][0]["ray"].__setitem__(2, 0.1),
            "lattice[0].ray is not a unit vector",
        ),
        (lambda j: j.pop("phases"), 'has no "phases"'),
        (lambda j: _phase(j)["squares"][3].pop(), "squares[3] does not have 4 corners"),
        (lambda j: j["lattice"][7].pop("phase"), 'lattice[7] has no "phase"'),
        (
            lambda j: j["phases"][1]["lattice_ids"].__setitem__(0, 0),
            "is dot 0 of phase 0, not 1",
        ),
        (lambda j: j["phases"][2]["lattice_ids"].pop(), "leaves out dot"),
        (lambda j: j.__setitem__("default_phase", "rows-9"), "is not a listed phase"),
    ],
)
def test_malformed_file_names_file_and_problem(tmp_path, edit, message):
    j = json.loads(pt.data_path("iphone-lidar.json").read_text())
    edit(j)
    bad = tmp_path / "bad-model.json"
    bad.write_text(json.dumps(j))
    with pytest.raises(ValueError) as e:
        pt.PatternModel.from_file(str(bad), EDITED_PHASE)
    assert "bad-model.json" in str(e.value) and message in str(e.value)


def test_truncated_file_is_refused(tmp_path):
    text = pt.data_path("iphone-lidar.json").read_text()
    bad = tmp_path / "cut.json"
    bad.write_text(text[: len(text) // 3])
    with pytest.raises(pt.PatternModelError, match="cut.json.*not valid JSON"):
        pt.PatternModel.from_file(str(bad))
