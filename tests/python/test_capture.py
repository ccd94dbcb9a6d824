"""Capture folders: round trip and clear refusals of broken folders; the shared
cases of docs/capture-folder.md (tests/vectors/capture-folders/), which the
firmware's reader must judge the same way."""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from patterntrack.camera import Camera
from patterntrack.capture import Capture, CaptureError, CaptureWriter, truth_peers
from patterntrack.sim.scenes import SceneOptions, write_simulation

CAM = Camera(64, 36, 50.0, 50.0, 31.5, 17.5, "pinhole", (-0.1, 0.01))


def _write(tmp_path, n=3, bits=8, depth=True, meta=True):
    w = CaptureWriter(tmp_path / "cap", CAM)
    rng = np.random.default_rng(0)
    frames = []
    for i in range(n):
        dtype = np.uint8 if bits == 8 else np.uint16
        img = rng.integers(0, 200, (36, 64)).astype(dtype)
        dep = rng.integers(0, 3000, (36, 64)).astype(np.uint16) if depth else None
        plane = {"n": [0.0, -0.6, -0.8], "d": -0.9}
        m = {"timestamp_s": 10 + i / 30, "exposure_s": 0.01, "row_time_s": 2e-5, "slot": 1}
        w.write(i, img, dep, plane, m if meta else None)
        frames.append((img, dep, plane, m))
    return tmp_path / "cap", frames


@pytest.mark.parametrize("bits", [8, 16])
def test_round_trip(tmp_path, bits):
    path, frames = _write(tmp_path, bits=bits)
    cap = Capture(path)
    assert cap.camera == CAM and cap.indices == [0, 1, 2] and cap.check() == 3
    for fr, (img, dep, plane, m) in zip(cap, frames):
        np.testing.assert_array_equal(fr.image, img)
        assert fr.image.dtype == img.dtype
        np.testing.assert_array_equal(fr.depth_mm, dep)
        np.testing.assert_allclose(fr.plane["n"], plane["n"])
        assert fr.plane["d"] == plane["d"]
        for k, v in m.items():
            assert fr.meta[k] == v
        assert fr.meta["index"] == fr.index and fr.meta["format"] == "patterntrack-frame/1"
        dm = fr.depth_m()
        assert np.isnan(dm[dep == 0]).all()
        np.testing.assert_allclose(dm[dep > 0], dep[dep > 0] / 1000.0)


def test_simulated_folder_round_trip(tmp_path):
    opts = SceneOptions(collision=True, ambient=False)
    path = write_simulation(tmp_path / "sim", "wall", 2, seed=1, options=opts)
    cap = Capture(path)
    assert cap.check() == 2
    fr = cap.frame(1)
    assert fr.depth_mm.shape == (360, 640) and fr.image.dtype == np.uint8
    peers = truth_peers(fr.meta)
    assert [p.role for p in peers] == ["peer", "collision"]
    assert peers[0].R.shape == (3, 3) and peers[0].points.shape == (len(peers[0].ids), 3)
    assert fr.timestamp_s == pytest.approx(cap.frame(0).timestamp_s + 1 / 30)


def test_optional_files_are_optional(tmp_path):
    path, _ = _write(tmp_path, depth=False, meta=False)
    fr = Capture(path).frame(0)
    assert fr.depth_mm is None and fr.meta == {} and fr.timestamp_s is None


def _expect(path, needle, index=None):
    with pytest.raises(CaptureError) as e:
        cap = Capture(path)
        if index is None:
            cap.check()
        else:
            cap.frame(index)
    assert needle in str(e.value), str(e.value)
    return str(e.value)


def test_missing_pieces(tmp_path):
    _expect(tmp_path / "nope", "no such directory")
    path, _ = _write(tmp_path)
    (path / "camera.json").rename(path / "cam.bak")
    msg = _expect(path, "camera.json: missing")
    assert str(path) in msg
    (path / "cam.bak").rename(path / "camera.json")
    (path / "frames" / "000001.png").unlink()
    _expect(path, "frames/000001.png: missing", 1)
    Capture(path).frame(2)  # the other frames still read


def test_bad_camera_json(tmp_path):
    path, _ = _write(tmp_path)
    (path / "camera.json").write_text('{"width": 64}')
    _expect(path, "camera.json: missing key")


def test_truncated_png(tmp_path):
    path, _ = _write(tmp_path)
    p = path / "frames" / "000002.png"
    p.write_bytes(p.read_bytes()[:-30])
    msg = _expect(path, "truncated PNG")
    assert "000002.png" in msg
    Capture(path).frame(0)  # the other frames still read


def test_corrupt_and_mismatched_images(tmp_path):
    path, _ = _write(tmp_path)
    f = path / "frames"
    (f / "000000.png").write_bytes(b"GIF89a....")
    _expect(path, "000000.png: not a PNG", 0)
    cv2.imwrite(str(f / "000000.png"), np.zeros((40, 64), np.uint8))
    _expect(path, "size 64x40 differs from camera.json 64x36", 0)
    cv2.imwrite(str(f / "000000.png"), np.zeros((36, 64, 3), np.uint8))
    _expect(path, "not a greyscale PNG without alpha", 0)
    cv2.imwrite(str(f / "000001.depth.png"), np.zeros((36, 64), np.uint8))
    _expect(path, "depth must be 16-bit greyscale", 1)
    cv2.imwrite(str(f / "000001.depth.png"), np.zeros((18, 32), np.uint16))
    _expect(path, "registered to the IR frame", 1)


def test_bad_json_companions(tmp_path):
    path, _ = _write(tmp_path)
    f = path / "frames"
    (f / "000000.plane.json").write_text('{"n": [0, 0, 2], "d": 1}')
    _expect(path, "unit vector", 0)
    (f / "000000.plane.json").write_text('{"n": [0, 1], "d": 1}')
    _expect(path, "'n' must be 3", 0)
    (f / "000001.json").write_text("[1, 2")
    _expect(path, "000001.json: not valid JSON", 1)
    (f / "000001.json").write_text(json.dumps({"index": 7}))
    _expect(path, "'index' is 7, the file name says 1", 1)
    (f / "000001.json").write_text(json.dumps({"timestamp_s": "soon"}))
    _expect(path, "'timestamp_s' must be a finite number", 1)
    (f / "000001.json").write_text(json.dumps({"truth": {"peers": [{"id": "x"}]}}))
    _expect(path, "bad truth", 1)


def test_stray_and_orphan_files(tmp_path):
    path, _ = _write(tmp_path)
    f = path / "frames"
    (f / ".DS_Store").write_text("ignored")
    Capture(path)
    (f / "notes.txt").write_text("x")
    _expect(path, "notes.txt: unexpected entry")
    (f / "notes.txt").unlink()
    (f / "000009.json").write_text("{}")
    assert Capture(path).indices == [0, 1, 2, 9]
    _expect(path, "frames/000009.png: missing", 9)


def test_writer_checks_and_refuses_to_clobber(tmp_path):
    path, _ = _write(tmp_path)
    with pytest.raises(CaptureError, match="already holds frames"):
        CaptureWriter(path, CAM)
    w = CaptureWriter(path, CAM, overwrite=True)
    _expect(path, "no NNNNNN.png frames")
    with pytest.raises(ValueError, match="shape"):
        w.write(0, np.zeros((10, 10), np.uint8))
    with pytest.raises(ValueError, match="uint16"):
        w.write(0, np.zeros((36, 64), np.uint8), depth_mm=np.zeros((36, 64), np.float32))
    with pytest.raises(ValueError, match="non-negative"):
        w.write(-1, np.zeros((36, 64), np.uint8))


VECTORS = Path(__file__).resolve().parents[1] / "vectors" / "capture-folders"
CASES = sorted(p.name for p in VECTORS.iterdir() if p.is_dir())


def test_there_are_shared_cases():
    assert len(CASES) >= 15


@pytest.mark.parametrize("case", CASES)
def test_shared_case_gives_its_expected_verdict(case):
    folder = VECTORS / case
    want = json.loads((folder / "expected.json").read_text())
    if isinstance(want["open"], dict):
        with pytest.raises(CaptureError) as e:
            Capture(folder)
        assert want["open"]["error"] in str(e.value), str(e.value)
        return
    cap = Capture(folder)
    assert cap.indices == [index for index, _ in want["frames"]]
    for index, verdict in want["frames"]:
        if verdict == "ok":
            cap.frame(index)
            continue
        with pytest.raises(CaptureError) as e:
            cap.frame(index)
        assert verdict["error"] in str(e.value), f"frame {index}: {e.value}"
