"""The aarch64 patterntrackd builds. The static file/sim build (`scripts/build.sh
aarch64-sim`) under qemu-aarch64 on a simulator capture folder gives the same dots as
the native build; qemu-user stands in for the Pi Zero 2 W here. The Pi's camera build
(`scripts/build.sh aarch64`) links the vendored libcamera 0.7 dynamically, as the Pi's
own libcamera provides it at run time; it says so in its ELF and in --version."""

from __future__ import annotations

import os
import shutil
import subprocess

import numpy as np
import pytest
from test_firmware_support import ROOT, daemon_binary, read_jsonl, simulate

AARCH64_SIM = ROOT / "build" / "aarch64-sim" / "firmware" / "patterntrackd"
AARCH64_CAMERA = ROOT / "build" / "aarch64" / "firmware" / "patterntrackd"
VENDOR = ROOT.parent / "shared" / "vendor"


def needed(binary) -> list[str]:
    """The ELF's DT_NEEDED entries (readelf from binutils)."""
    readelf = shutil.which("aarch64-linux-gnu-readelf") or shutil.which("readelf")
    out = subprocess.run([readelf, "-d", str(binary)], capture_output=True, text=True).stdout
    return [ln.split("[", 1)[1].rstrip("]") for ln in out.splitlines() if "(NEEDED)" in ln]


def test_aarch64_binary_matches_native(tmp_path):
    qemu = shutil.which("qemu-aarch64")
    if not qemu:
        pytest.skip("qemu-aarch64 not installed (qemu-user)")
    if not AARCH64_SIM.is_file():
        pytest.skip("aarch64 file/sim build missing: scripts/build.sh aarch64-sim")
    native = daemon_binary("release", "check")
    kind = subprocess.run(["file", "-b", str(AARCH64_SIM)], capture_output=True, text=True).stdout
    assert "aarch64" in kind and "statically linked" in kind
    folder = simulate(tmp_path / "cap", "wall", 4, 11, "--distortion", "radial")
    outs = {}
    for name, cmd in (("native", [str(native)]), ("aarch64", [qemu, str(AARCH64_SIM)])):
        out = tmp_path / f"{name}.jsonl"
        r = subprocess.run(
            [*cmd, "--source", f"file:{folder}", "--link", f"jsonl:{out}", "--once"],
            capture_output=True,
            text=True,
            timeout=120,
            check=False,
        )
        assert r.returncode == 0, r.stderr
        outs[name] = [j for j in read_jsonl(out) if j["type"] == "dot_frame"]
    a, b = outs["native"], outs["aarch64"]
    assert len(a) == len(b) == 4
    for fa, fb in zip(a, b):
        assert fa["flags"] == fb["flags"] and len(fa["dots"]) == len(fb["dots"]) > 10
        pa = np.array([[d["u"], d["v"]] for d in fa["dots"]])
        pb = np.array([[d["u"], d["v"]] for d in fb["dots"]])
        assert np.abs(pa - pb).max() < 1e-3
        for da, db in zip(fa["dots"], fb["dots"]):
            assert da["quality"] == db["quality"] and da["area"] == db["area"]
            if da["point"] is not None:
                assert np.abs(np.array(da["point"]) - np.array(db["point"])).max() < 1e-5


def test_aarch64_sim_build_says_it_has_no_camera():
    qemu = shutil.which("qemu-aarch64")
    if not qemu or not AARCH64_SIM.is_file():
        pytest.skip("needs qemu-aarch64 and scripts/build.sh aarch64-sim")
    r = subprocess.run([qemu, str(AARCH64_SIM), "--version"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "camera: none (built without libcamera)" in r.stdout


def test_aarch64_camera_build_links_the_pi_libcamera():
    if not any(VENDOR.glob("libcamera-*.tar.gz")):
        pytest.skip(f"no vendored libcamera in {VENDOR}: the camera build is skipped")
    if not AARCH64_CAMERA.is_file():
        pytest.skip("aarch64 camera build missing: scripts/build.sh aarch64")
    kind = subprocess.run(["file", "-b", str(AARCH64_CAMERA)], capture_output=True, text=True)
    assert "aarch64" in kind.stdout and "dynamically linked" in kind.stdout
    libs = needed(AARCH64_CAMERA)
    assert "libcamera.so.0.7" in libs and "libcamera-base.so.0.7" in libs
    # libgpiod is linked in (the Pi's release may ship libgpiod 2); no build-machine RUNPATH.
    assert not any(lib.startswith("libgpiod") for lib in libs)
    dyn = subprocess.run(["readelf", "-d", str(AARCH64_CAMERA)], capture_output=True, text=True)
    assert "RUNPATH" not in dyn.stdout and "RPATH" not in dyn.stdout
    # Under qemu with the cached sysroot standing in for the Pi's /usr/lib.
    qemu = shutil.which("qemu-aarch64")
    prefix = subprocess.run(
        [str(ROOT / "scripts" / "libcamera.sh"), "aarch64"], capture_output=True, text=True
    ).stdout.strip()
    if not qemu or not prefix:
        pytest.skip("needs qemu-aarch64 and the cached aarch64 libcamera")
    env = {**os.environ, "QEMU_LD_PREFIX": "/usr/aarch64-linux-gnu"}
    env["QEMU_SET_ENV"] = f"LD_LIBRARY_PATH={prefix}/lib:/usr/lib/aarch64-linux-gnu"
    r = subprocess.run(
        [qemu, str(AARCH64_CAMERA), "--version"], capture_output=True, text=True, env=env
    )
    assert r.returncode == 0, r.stderr
    assert "camera: libcamera 0.7.1" in r.stdout
