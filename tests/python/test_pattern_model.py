"""Pattern model through the Python API: shape, geometry and refusal of bad files."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import patterntrack as pt
import pytest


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
    # Squares of every phase have the same shape: 1 column by 2 row pitches.
    sq = phase.squares
    np.testing.assert_allclose(phase.plane[sq[:, 1]] - phase.plane[sq[:, 0]], [[1.0, 0.0]] * 81)
    np.testing.assert_allclose(phase.plane[sq[:, 3]] - phase.plane[sq[:, 0]], [[0.0, 1.24]] * 81)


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
    np.testing.assert_allclose(right, np.tile([1.0, 0.0], (81, 1)), atol=1e-9)
    np.testing.assert_allclose(down, np.tile([0.0, 1.24], (81, 1)), atol=1e-9)


def test_grid_index_covers_nine_minigrids(model):
    g = model.grid_index
    assert set(map(tuple, g[:, 1:3])) == {(x, y) for x in (-1, 0, 1) for y in (-1, 0, 1)}
    assert sorted(set(g[:, 3])) == [2, 6, 10, 14]


def test_unknown_builtin_lists_the_available_ones():
    with pytest.raises(ValueError, match="iphone-lidar"):
        pt.PatternModel.builtin("quest-3")


def test_generator_output_matches_shipped_file(tmp_path):
    """The shipped model is exactly what the generator writes (no hand edits)."""
    gen = Path(__file__).resolve().parents[2] / "patterns" / "generate_iphone_lidar.py"
    out = tmp_path / "gen.json"
    subprocess.run([sys.executable, str(gen), "--out", str(out)], check=True, capture_output=True)
    assert json.loads(out.read_text()) == json.loads(pt.data_path("iphone-lidar.json").read_text())


@pytest.mark.parametrize(
    "edit, message",
    [
        (
            lambda j: j["lattice"][0]["ray"].__setitem__(2, 0.1),
            "lattice[0].ray is not a unit vector",
        ),
        (lambda j: j.pop("phases"), 'has no "phases"'),
        (lambda j: j["phases"][0]["squares"][3].pop(), "squares[3] does not have 4 corners"),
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
        pt.PatternModel.from_file(str(bad))
    assert "bad-model.json" in str(e.value) and message in str(e.value)


def test_truncated_file_is_refused(tmp_path):
    text = pt.data_path("iphone-lidar.json").read_text()
    bad = tmp_path / "cut.json"
    bad.write_text(text[: len(text) // 3])
    with pytest.raises(pt.PatternModelError, match="cut.json.*not valid JSON"):
        pt.PatternModel.from_file(str(bad))
