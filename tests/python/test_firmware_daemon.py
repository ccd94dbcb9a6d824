"""patterntrackd end to end on simulator capture folders: the command line of
docs/design.md, the jsonl and UDP links, and the faults that must not crash it.

The simulator stands in for the camera and the scene here (no Pi, no phone)."""

from __future__ import annotations

import json
import socket
import subprocess

import numpy as np
import pytest
from test_firmware_support import copy_folder, daemon_binary, read_jsonl, simulate, truth


@pytest.fixture(scope="module")
def daemon():
    return daemon_binary("release", "check")


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return simulate(tmp_path_factory.mktemp("sim") / "cap", "table", 3, 5)


def run(daemon, *args, timeout=60):
    return subprocess.run(
        [str(daemon), *args], capture_output=True, text=True, timeout=timeout, check=False
    )


def test_jsonl_dots_match_the_simulator_truth(daemon, folder, tmp_path):
    out = tmp_path / "dots.jsonl"
    r = run(daemon, "--source", f"file:{folder}", "--link", f"jsonl:{out}", "--once")
    assert r.returncode == 0, r.stderr
    frames = [j for j in read_jsonl(out) if j["type"] == "dot_frame"]
    assert [f["sequence"] for f in frames] == [0, 1, 2]
    for i, f in enumerate(frames):
        assert (f["width"], f["height"]) == (640, 360)
        assert f["exposure_us"] > 0 and f["row_time_ns"] > 0
        cents, snrs, points = truth(folder, i)
        det = np.array([[d["u"], d["v"]] for d in f["dots"]])
        dist = np.linalg.norm(cents[:, None] - det[None], axis=2)
        nearest = dist.argmin(axis=1)
        hit = dist[np.arange(len(cents)), nearest] < 1.0
        strong = snrs >= 10
        assert hit[strong].mean() >= 0.97
        assert np.median(dist.min(axis=1)[hit & strong]) < 0.1
        # Lifted on the frame's depth map: 3D points near the truth (IR camera frame).
        errs = []
        for k in np.nonzero(hit & strong)[0]:
            d = f["dots"][nearest[k]]
            assert d["area"] >= 1 and d["intensity"] > 0
            if d["point"] is not None:
                errs.append(np.linalg.norm(np.array(d["point"]) - points[k]))
        assert len(errs) >= 0.9 * (hit & strong).sum()
        assert np.median(errs) < 0.01


def test_stdout_link_and_usage(daemon, folder):
    r = run(daemon, "--source", f"file:{folder}", "--link", "-", "--once")
    assert r.returncode == 0
    lines = [json.loads(x) for x in r.stdout.splitlines()]
    assert [x["sequence"] for x in lines if x["type"] == "dot_frame"] == [0, 1, 2]
    assert all(x["type"] in ("dot_frame", "status") for x in lines)
    r = run(daemon)
    assert r.returncode == 2 and "usage: patterntrackd" in r.stderr
    r = run(daemon, "--source", "webcam", "--link", "-")
    assert r.returncode == 2 and "unknown source" in r.stderr


def test_bad_frame_is_logged_and_skipped(daemon, folder, tmp_path):
    bad = copy_folder(folder, tmp_path / "bad")
    png = bad / "frames" / "000001.png"
    png.write_bytes(png.read_bytes()[:200])  # truncated
    out = tmp_path / "dots.jsonl"
    r = run(daemon, "--source", f"file:{bad}", "--link", f"jsonl:{out}", "--once")
    assert r.returncode == 0, r.stderr
    assert "skipping bad frame" in r.stderr and "000001.png" in r.stderr
    assert len([j for j in read_jsonl(out) if j["type"] == "dot_frame"]) == 2


def test_faults_at_start_give_clear_messages(daemon, folder, tmp_path):
    cfg = tmp_path / "bad.json"
    cfg.write_text('{"detector": {"threshold_sigm": 5}}')
    r = run(daemon, "--source", f"file:{folder}", "--link", "-", "--config", str(cfg))
    assert r.returncode == 2 and "detector.threshold_sigm: unknown key" in r.stderr
    cfg.write_text("{not json")
    r = run(daemon, "--source", f"file:{folder}", "--link", "-", "--config", str(cfg))
    assert r.returncode == 2 and "not valid JSON" in r.stderr
    r = run(daemon, "--source", f"file:{tmp_path / 'nowhere'}", "--link", "-")
    assert r.returncode == 1 and "not a directory" in r.stderr
    r = run(daemon, "--source", "sim", "--link", "-")
    assert r.returncode == 1 and "sim source needs a capture folder" in r.stderr
    # No camera on this machine: libcamera reports it (or the build has no libcamera).
    cam = tmp_path / "camera.json"
    cam.write_text((folder / "camera.json").read_text())
    cfg.write_text(json.dumps({"camera": {"camera_file": str(cam)}}))
    r = run(daemon, "--source", "libcamera", "--link", "-", "--config", str(cfg))
    assert r.returncode == 1
    assert "no camera found" in r.stderr or "built without libcamera" in r.stderr


def test_udp_link_sends_wire_dot_frames(daemon, folder):
    wire = pytest.importorskip("patterntrack.wire")
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(5)
    port = rx.getsockname()[1]
    r = run(daemon, "--source", f"file:{folder}", "--link", f"udp://127.0.0.1:{port}", "--once")
    assert r.returncode == 0, r.stderr
    types, dots = [], []
    rx.settimeout(0.5)
    try:
        while True:
            msg = wire.decode(rx.recv(65536))
            types.append(wire.payload_type_name(msg.payload))
            if isinstance(msg.payload, wire.DotFrame):
                dots.append(len(msg.payload.pixels))
    except socket.timeout:
        pass
    rx.close()
    assert types[0] == "device_info" or "DeviceInfo" in types[0]
    assert len(dots) == 3 and min(dots) > 20


def test_sim_source_paces_in_real_time(daemon, folder, tmp_path):
    cfg = tmp_path / "sim.json"
    cfg.write_text(json.dumps({"sim": {"dir": str(folder), "fps": 20}}))
    r = run(daemon, "--source", "sim", "--link", "-", "--config", str(cfg), "--once")
    assert r.returncode == 0, r.stderr
    frames = [json.loads(x) for x in r.stdout.splitlines()]
    frames = [f for f in frames if f["type"] == "dot_frame"]
    t = np.array([f["exposure_start_ns"] for f in frames]) * 1e-9
    assert len(t) == 3
    assert np.all(np.abs(np.diff(t) - 0.05) < 0.03)  # live timestamps at ~20 fps


@pytest.mark.parametrize("lens", ["radial", "fisheye"])
def test_distorted_lenses_lift_like_the_simulator(daemon, tmp_path, lens):
    """camera.json means the same to the C++ camera model as to camera.py (cv2):
    dots seen through a distorted lens, lifted on the frame's exact plane (no
    depth map, so only the lens model and the centroid enter), land on the truth."""
    folder = simulate(tmp_path / lens, "wall", 2, 21, "--distortion", lens, "--no-depth")
    assert json.loads((folder / "camera.json").read_text())["dist"]
    out = tmp_path / "dots.jsonl"
    r = run(daemon, "--source", f"file:{folder}", "--link", f"jsonl:{out}", "--once")
    assert r.returncode == 0, r.stderr
    for i, f in enumerate(j for j in read_jsonl(out) if j["type"] == "dot_frame"):
        cents, snrs, points = truth(folder, i)
        det = np.array([[d["u"], d["v"]] for d in f["dots"]])
        dist = np.linalg.norm(cents[:, None] - det[None], axis=2)
        errs = []
        for k in np.nonzero((dist.min(axis=1) < 1.0) & (snrs >= 10))[0]:
            p = f["dots"][dist[k].argmin()]["point"]
            if p is not None:
                errs.append(np.linalg.norm(np.array(p) - points[k]))
        assert len(errs) > 20
        assert np.median(errs) < 0.001
