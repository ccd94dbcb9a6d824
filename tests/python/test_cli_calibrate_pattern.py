"""`patterntrack calibrate pattern` on the real IR photos of the LiDAR pattern
(../shared/data/ir-lidar-pattern, skipped when absent) and on simulated photos
(known truth): lattice ids, the fit, the report and the refusal of bad photos."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import patterntrack as pt
import pytest
from patterntrack import pattern_geometry as pg
from patterntrack.camera import Camera
from patterntrack.sim.emitter_geometry import real_emitter_rays
from patterntrack.sim.pattern_photo import render_pattern_photo
from patterntrack_cli import cli
from patterntrack_cli.calib.pattern import find_pattern

HERE = Path(__file__).resolve().parent
REAL = HERE.parents[1] / ".." / "shared" / "data" / "ir-lidar-pattern"
APPROX = HERE / "data" / "approx-camera-640x480.json"
TRUE_CAMERA = Camera(640, 480, 386.0, 386.0, 321.4, 238.2, "pinhole", (-0.01, 0.0))
needs_real = pytest.mark.skipif(not REAL.is_dir(), reason=f"{REAL} absent")


@pytest.fixture(scope="module")
def emitter():
    pub = pt.PatternModel.builtin("iphone-lidar-published", "all")
    return real_emitter_rays(pub, np.random.default_rng(5), 1.5, 0.0)


@pytest.fixture(scope="module")
def sim_photo(emitter, tmp_path_factory):
    """A photo with phase 1 missing and the other three at unequal brightness."""
    img, truth = render_pattern_photo(
        emitter, TRUE_CAMERA, np.random.default_rng(7), phase_brightness=(1.0, 0.0, 0.6, 0.35)
    )
    path = tmp_path_factory.mktemp("sim") / "sim.png"
    cv2.imwrite(str(path), img)
    return path, img, truth


def test_simulated_photo_gets_the_true_lattice_ids(sim_photo):
    _, img, truth = sim_photo
    got = find_pattern("sim", img, Camera.load(APPROX), pg.LatticeGeometry().rays())
    assert not isinstance(got, str), got
    truth_px = dict(zip(truth.lattice_ids.tolist(), truth.pixels))
    # the faintest phase fades below detection at the image edges (~7 % of its dots)
    assert len(got.lattice_ids) >= 0.9 * len(truth.lattice_ids)
    err = [np.linalg.norm(truth_px[i] - p) for i, p in zip(got.lattice_ids, got.pixels)]
    assert np.median(err) < 0.3 and max(err) < 1.5  # every match is its own dot
    assert got.phases == (0, 2, 3) and got.rows_certain


def _run(args, capsys):
    rc = cli.main(["calibrate", "pattern", *map(str, args)])
    out = capsys.readouterr()
    return rc, out.out, out.err


@needs_real
def test_real_photos_fit_report_and_file(tmp_path, capsys):
    out = tmp_path / "pattern.json"
    photos = [REAL / "ipad_Infrared_01.png", REAL / "ipad_Infrared_02.png"]
    rc, text, err = _run([*photos, "--camera", APPROX, "-o", out], capsys)
    assert rc == 0, err
    rows = {line.split()[0]: line.split() for line in text.splitlines() if line.startswith("ipad")}
    assert set(rows) == {p.name for p in photos}
    assert all(int(r[1]) >= 565 for r in rows.values())
    overall = next(line for line in text.splitlines() if line.startswith("overall RMS"))
    fitted = float(overall.split()[2])
    published = float(overall.split("leaves ")[1].split()[0])
    assert fitted < 0.7 * published
    j = json.loads(out.read_text())
    assert j["format"] == "patterntrack-pattern/2"
    p = j["parameters"]
    assert p["minigrid_step_x"]["determined_by"] == "fit" and p["minigrid_step_x"]["sigma"] > 0
    assert p["sphere_scale"]["determined_by"] == "published" and p["sphere_scale"]["sigma"] is None
    assert [d["photo"] for d in j["provenance"]["data_used"]] == [p.name for p in photos]
    model = pt.PatternModel.from_file(str(out), "all")
    assert len(model) == 576
    plot = cv2.imread(str(tmp_path / "pattern-residuals.png"))
    assert plot is not None and plot.shape[0] > 200


def test_bad_photos_are_named_and_skipped(sim_photo, tmp_path, capsys):
    path, img, _ = sim_photo
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((480, 640), 30, np.uint8))
    noise = tmp_path / "noise.png"
    cv2.imwrite(str(noise), np.random.default_rng(1).integers(0, 255, (480, 640), dtype=np.uint8))
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), img[:240, :320])
    # not planar: the surface bent by a few pixels
    yy, xx = np.mgrid[0:480, 0:640].astype(np.float32)
    bent = cv2.remap(img, xx + 5 * np.sin(yy / 40), yy + 5 * np.sin(xx / 45), cv2.INTER_LINEAR)
    warped = tmp_path / "bent.png"
    cv2.imwrite(str(warped), bent)
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"not a png")
    out = tmp_path / "m.json"
    rc, text, err = _run(
        [path, blank, noise, small, warped, junk, "--camera", APPROX, "-o", out], capsys
    )
    assert rc == 0, err
    assert "skipped blank.png: no pattern" in text
    assert "skipped noise.png:" in text
    assert "skipped small.png: image is 320x240" in text
    assert "skipped bent.png: not planar" in text
    assert "skipped junk.png: not a readable image" in text
    assert json.loads(out.read_text())["provenance"]["data_used"][0]["photo"] == "sim.png"


def test_no_usable_photo_is_an_error(tmp_path, capsys):
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.zeros((480, 640), np.uint8))
    out = tmp_path / "m.json"
    rc, _, err = _run([blank, "--camera", APPROX, "-o", out], capsys)
    assert rc == 1 and "no usable photo" in err and not out.exists()


def test_unknown_start_model_is_refused(tmp_path, capsys):
    rc, _, err = _run(
        [tmp_path, "--camera", APPROX, "-o", tmp_path / "m.json", "--start", "quest-3"], capsys
    )
    assert rc == 1 and "quest-3" in err
