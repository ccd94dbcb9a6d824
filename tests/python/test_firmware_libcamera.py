"""patterntrackd's libcamera source against the real library: the vendored libcamera 0.7
(`scripts/build.sh camera`, cached by scripts/libcamera.sh) with its `virtual` pipeline
handler streams simulator frames (as JPEG files, its only input; NV12 out) through the
daemon, whose dots must match the simulator's truth.

What stands in here: the virtual camera for the sensor and the Pi's ISP (it has no
exposure, gain or frame-duration controls and reports only SensorTimestamp), and
kernel_standin.c for two kernel facilities this machine lacks: the media subsystem's
sysfs directory (an empty one: no media device here, which is true) and the udmabuf
driver (no dma-heap nor /dev/udmabuf here); see that file for exactly what it replaces."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from test_firmware_support import ROOT, read_jsonl, simulate, truth

VENDOR = ROOT.parent / "shared" / "vendor"
CAMERA_BUILD = ROOT / "build" / "camera" / "firmware" / "patterntrackd"
FRAMES_CAMERA = "PatternTrackFrames"  # cmake/libcamera-virtual.yaml
BARS_CAMERA = "PatternTrackBars"


@pytest.fixture(scope="module")
def daemon():
    if not any(VENDOR.glob("libcamera-*.tar.gz")):
        pytest.skip(f"no vendored libcamera in {VENDOR}: the libcamera source is not tested")
    if not CAMERA_BUILD.is_file():
        pytest.skip("camera build missing: scripts/build.sh camera")
    return CAMERA_BUILD


@pytest.fixture(scope="module")
def standin(tmp_path_factory):
    cc = shutil.which("cc") or shutil.which("gcc")
    if not cc:
        pytest.skip("no C compiler for the kernel stand-in")
    out = tmp_path_factory.mktemp("standin") / "kernel_standin.so"
    (out.parent / "no-media-devices").mkdir()
    src = Path(__file__).with_name("kernel_standin.c")
    subprocess.run([cc, "-shared", "-fPIC", "-O2", "-o", str(out), str(src), "-ldl"], check=True)
    return out


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """A simulator capture folder, its frames as JPEG files for the virtual camera,
    and a working directory holding them where the camera's config looks."""
    import cv2

    root = tmp_path_factory.mktemp("virtual")
    folder = simulate(root / "cap", "wall", 2, 11)
    frames = root / "run" / "patterntrack-virtual-frames"
    frames.mkdir(parents=True)
    for i in range(2):
        img = cv2.imread(str(folder / "frames" / f"{i:06d}.png"), cv2.IMREAD_UNCHANGED)
        if img.dtype != np.uint8:
            img = (img >> 8).astype(np.uint8)
        cv2.imwrite(str(frames / f"{i:06d}.jpg"), img, [cv2.IMWRITE_JPEG_QUALITY, 100])
    return folder, root / "run"


def config(tmp_path: Path, folder: Path) -> Path:
    cfg = {
        "camera": {
            "camera_file": str(folder / "camera.json"),
            "width": 640,
            "height": 360,
            "exposure_us": 1000,
            "sensor_mode": "auto",  # the virtual camera has no sensor modes
            "tuning_file": "default",
            "buffers": 4,
        },
        "lifter": {"plane": {"n": [0, 0, -1], "d": 1.0}},
    }
    path = tmp_path / "patterntrackd.json"
    path.write_text(json.dumps(cfg))
    return path


def run_daemon(daemon, cwd, env, args, seconds):
    """Runs patterntrackd for `seconds` (then SIGTERM) or until it exits."""
    p = subprocess.Popen(
        [str(daemon), *args], cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    try:
        p.wait(seconds)
    except subprocess.TimeoutExpired:
        p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=30)
    return p.returncode, err.decode()


def camera_env(standin: Path | None, media: bool = True, udmabuf: bool = True) -> dict:
    """The environment for patterntrackd: with `standin` preloaded, `media` and
    `udmabuf` select which of its two replacements may apply."""
    env = {**os.environ, "LIBCAMERA_LOG_LEVELS": "*:WARN"}
    env.pop("LIBCAMERA_RPI_TUNING_FILE", None)
    for key in ("LD_PRELOAD", "PATTERNTRACK_STANDIN_MEDIA_DIR", "PATTERNTRACK_STANDIN_UDMABUF"):
        env.pop(key, None)
    if standin:
        env["LD_PRELOAD"] = str(standin)
        if media:
            env["PATTERNTRACK_STANDIN_MEDIA_DIR"] = str(standin.parent / "no-media-devices")
        if udmabuf:
            env["PATTERNTRACK_STANDIN_UDMABUF"] = "1"
    return env


def test_streams_dots_from_the_virtual_camera(daemon, standin, scene, tmp_path):
    folder, cwd = scene
    out = tmp_path / "dots.jsonl"
    args = ["--source", f"libcamera:{FRAMES_CAMERA}", "--link", f"jsonl:{out}"]
    t0 = time.monotonic_ns()
    rc, err = run_daemon(
        daemon, cwd, camera_env(standin), [*args, "--config", str(config(tmp_path, folder))], 4
    )
    t1 = time.monotonic_ns()
    assert rc == 0, err
    assert f"camera {FRAMES_CAMERA}" in err and "NV12" in err
    frames = [j for j in read_jsonl(out) if j["type"] == "dot_frame"]
    assert len(frames) >= 30, err  # ~3 s at 30 fps after start-up
    seqs = [f["sequence"] for f in frames]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    # Exposure start on the module clock: SensorTimestamp - the (configured) exposure.
    starts = np.array([f["exposure_start_ns"] for f in frames])
    assert np.all(np.diff(starts) > 0)
    assert t0 - 1_000_000 < starts[0] and starts[-1] < t1
    assert all(f["exposure_us"] == 1000 for f in frames)
    # Each image is shown for 4 frames, in file order: frame k's dots are image (k // 4) % 2's.
    matched = 0
    for f in frames:
        det = np.array([[d["u"], d["v"]] for d in f["dots"]])
        best = None
        for i in range(2):
            cents, snrs, _ = truth(folder, i)
            strong = cents[snrs >= 10]
            dist = np.linalg.norm(strong[:, None] - det[None], axis=2).min(axis=1)
            recall = (dist < 1.0).mean()
            if best is None or recall > best[0]:
                best = (recall, np.median(dist[dist < 1.0]))
        assert best[0] >= 0.9, f"frame {f['sequence']}: recall {best[0]:.2f}"
        assert best[1] < 0.25  # JPEG (quality 100) and NV12 on the way: a little blur
        matched += 1
    assert matched == len(frames)


def test_camera_errors_are_clear_and_do_not_crash(daemon, standin, scene, tmp_path):
    folder, cwd = scene
    cfg = str(config(tmp_path, folder))
    for source, want in (
        ("libcamera:7", "camera index 7 out of range (2 cameras)"),
        ("libcamera:NoSuchCamera", "no camera with id 'NoSuchCamera'"),
    ):
        rc, err = run_daemon(
            daemon,
            cwd,
            camera_env(standin),
            ["--source", source, "--link", "-", "--config", cfg],
            30,
        )
        assert rc == 1, err
        assert want in err


def start_bars_once(daemon, scene, tmp_path, env):
    """Runs the daemon once on the virtual bars camera under `env`: (exit code, stderr)."""
    folder, cwd = scene
    cfg = str(config(tmp_path, folder))
    args = ["--source", f"libcamera:{BARS_CAMERA}", "--link", "-", "--config", cfg, "--once"]
    return run_daemon(daemon, cwd, env, args, 30)


MEDIA_SYSFS = ("/sys/subsystem/media/devices", "/sys/bus/media/devices", "/sys/class/media/devices")


def test_without_the_media_standin_the_manager_cannot_start(daemon, standin, scene, tmp_path):
    """Shows what the media stand-in replaces: built without udev, libcamera lists media
    devices from sysfs, and a kernel without the media subsystem has no such folder."""
    if any(Path(p).is_dir() for p in MEDIA_SYSFS):
        pytest.skip("this machine has the media subsystem's sysfs folder: no stand-in needed")
    rc, err = start_bars_once(daemon, scene, tmp_path, camera_env(standin, media=False))
    assert rc == 1, err
    assert "No valid sysfs media device directory" in err


def test_without_the_udmabuf_standin_buffers_cannot_be_allocated(daemon, standin, scene, tmp_path):
    """Shows what the udmabuf stand-in replaces: without it (and without a dma-heap or
    udmabuf here) libcamera cannot allocate the virtual camera's buffers."""
    if Path("/dev/udmabuf").exists() or Path("/dev/dma_heap").exists():
        pytest.skip("this machine has udmabuf or a dma-heap: no stand-in needed")
    rc, err = start_bars_once(daemon, scene, tmp_path, camera_env(standin, udmabuf=False))
    assert rc == 1, err
    assert "cannot allocate camera buffers" in err


def test_version_names_the_libcamera(daemon):
    r = subprocess.run([str(daemon), "--version"], capture_output=True, text=True, check=True)
    lines = r.stdout.splitlines()
    assert lines[0].startswith("patterntrackd ")
    assert "camera: libcamera 0.7.1 (loaded: v0.7.1" in r.stdout
