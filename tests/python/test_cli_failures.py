"""The command line on bad input: a message and a documented exit status, never a
traceback, nothing lost or left behind; damaged recordings are replayed as far as they
are intact and the damage is reported (exit 1 unless --accept-damaged); a capture
folder recorded through the real patterntrackd keeps every dot as the module sent it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import patterntrack as pt
import pytest
from patterntrack import wire
from patterntrack.camera import Camera
from patterntrack_cli import cli, pairing_store, replay
from patterntrack_cli.recordings import DotLog
from test_cli_session import free_port, paired_module

REPO = Path(__file__).resolve().parents[2]
MID = 0x00000000C0FFEE01
needs_tracker = pytest.mark.skipif(not hasattr(pt, "Tracker"), reason="SDK Tracker not built")


@pytest.fixture(autouse=True)
def config_home(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "cfg"))


def daemon_or_skip() -> Path:
    from test_cli_pair import native_daemon

    d = native_daemon()
    if d is None:
        pytest.skip("patterntrackd is not built for this machine (scripts/build.sh release)")
    return d


def run_cli(*args: str, **kw) -> subprocess.CompletedProcess:
    env = dict(os.environ, **kw.pop("env", {}))
    return subprocess.run([sys.executable, "-m", "patterntrack_cli.cli", *args],
                          capture_output=True, text=True, env=env, timeout=120, **kw)  # fmt: skip


# ----------------------------------------------------------------------------- usage


def test_usage_errors_exit_2_and_failures_exit_1(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["simulate", "--no-such-option"])
    assert e.value.code == 2
    assert cli.main(["simulate", "--frames", "2"]) == 2
    err = capsys.readouterr().err
    assert "-o/--out DIR is required" in err and "--help" in err
    assert cli.main(["simulate", "-o", str(tmp_path / "c"), "--frames", "0"]) == 2
    capsys.readouterr()
    # A failure that is not about the command line: exit 1.
    assert cli.main(["replay", str(tmp_path / "none.ptlog")]) == 1
    # The usage line shows -o as required.
    with pytest.raises(SystemExit):
        cli.main(["simulate", "--help"])
    assert "simulate -o DIR" in capsys.readouterr().out


def test_output_pipe_closed_early_is_quiet(tmp_path):
    out = tmp_path / "cap"
    p = subprocess.run(
        f"{sys.executable} -m patterntrack_cli.cli simulate -o {out} --frames 1 | head -c 0",
        shell=True, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert "Traceback" not in p.stderr and "BrokenPipe" not in p.stderr, p.stderr
    assert (out / "camera.json").is_file()  # the work itself was done


def test_short_module_ids_name_the_same_pairing(tmp_path, capsys):
    pairing_store.save({"module_id": f"{MID:016x}", "link": "udp://127.0.0.1:1", "key": "00",
                        "app_token": "tok-1"})  # fmt: skip
    for short in ("c0ffee01", "0xC0FFEE01", "00000000c0ffee01"):
        assert pairing_store.load(short)["module_id"] == f"{MID:016x}"
    pairing_store.update("c0ffee01", camera={"width": 640})
    assert pairing_store.load(f"{MID:016x}")["camera"] == {"width": 640}
    assert cli.main(["pair", "--show-token", "c0ffee01"]) == 0
    assert capsys.readouterr().out.strip() == "tok-1"
    # calibrate resolves --module through the same store: an unknown short id says so.
    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps(Camera.module_ir().to_dict()))
    assert cli.main(["calibrate", "extrinsics", "--ir", ".", "--phone", ".", "--ir-camera",
                     str(cam), "--phone-camera", str(cam), "--square", "0.03",
                     "--module", "c0ffee02"]) == 1  # fmt: skip
    assert "00000000c0ffee02" in capsys.readouterr().err


# ----------------------------------------------------------------------------- record


def test_record_output_paths_are_checked_and_a_failed_record_leaves_nothing(tmp_path, capsys):
    assert cli.main(["record", "-o", str(tmp_path / "missing" / "s.ptlog"), "--frames", "1"]) == 1
    assert "no such folder" in capsys.readouterr().err
    assert cli.main(["record", "-o", str(tmp_path), "--frames", "1"]) == 1
    assert "is a folder" in capsys.readouterr().err
    # Paired, but the module is silent: nothing arrives, nothing is left behind.
    pairing_store.save({"module_id": f"{MID:016x}", "link": f"udp://127.0.0.1:{free_port()}",
                        "key": bytes(32).hex()})  # fmt: skip
    out = tmp_path / "s.ptlog"
    assert cli.main(["record", "-o", str(out), "--duration", "0.3"]) == 1
    assert "nothing written" in capsys.readouterr().err
    assert not out.exists() and not list(tmp_path.glob(".s.ptlog*"))
    # So the retry is not blocked by a stale file.
    port = free_port()
    mod = paired_module(port)
    try:
        assert cli.main(["record", "-o", str(out), "--frames", "3", "--duration", "10"]) == 0
    finally:
        mod.stop()
    assert len(list(DotLog(out))) == 3


def _daemon_jsonl(daemon: Path, folder: Path, tmp: Path) -> list[dict]:
    cfg = tmp / "d.json"
    cfg.write_text(json.dumps({"module_id": 0xCAB7, "file": {"fps": 0}}))
    cmd = [str(daemon), "--source", f"file:{folder}", "--link", "jsonl:-", "--config", str(cfg)]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    return [j for j in map(json.loads, p.stdout.splitlines()) if j.get("type") == "dot_frame"]


def test_record_capture_keeps_every_dot_as_the_module_sent_it(tmp_path, capsys):
    daemon = daemon_or_skip()
    folder = tmp_path / "cap"
    assert cli.main(["simulate", "-o", str(folder), "--frames", "3", "--outliers"]) == 0
    # Frame 1 without depth or plane: its dots cannot be lifted, and are sent unlifted.
    (folder / "frames" / "000001.depth.png").unlink()
    (folder / "frames" / "000001.plane.json").unlink()
    out = tmp_path / "cap.ptlog"
    assert cli.main(["record", "--capture", str(folder), "-o", str(out),
                     "--daemon", str(daemon)]) == 0  # fmt: skip
    sent = _daemon_jsonl(daemon, folder, tmp_path)
    frames = []
    d = wire.Deframer()
    for m in d.feed(out.read_bytes()):
        frames.append(wire.decode(m).payload)
    assert len(frames) == len(sent) == 3
    unlifted = 0
    for f, j in zip(frames, sent):
        assert f.sequence == j["sequence"] and f.exposure_us == j["exposure_us"]
        assert (f.width_px, f.height_px) == (j["width"], j["height"])
        dots = j["dots"]
        assert len(f.pixels) == len(dots)  # unlifted dots too
        q = np.asarray(f.quality).ravel()
        assert q.tolist() == [d["quality"] for d in dots]
        assert np.asarray(f.area).ravel().tolist() == [d["area"] for d in dots]
        inten = np.asarray(f.intensity, float).ravel()
        want = np.array([d["intensity"] for d in dots])
        assert np.all(want > 0)
        # The wire's intensity code: c = round(8 log2(1 + I)), steps of 2^(1/8) (PROTOCOL.md).
        assert np.all(np.abs(np.log2(1 + inten) - np.log2(1 + want)) <= 1 / 16 + 1e-9)
        lifted = [d["point"] is not None for d in dots]
        unlifted += lifted.count(False)
        assert ((q & int(wire.DotQuality.LIFTED)) != 0).tolist() == lifted
    assert unlifted > 0, "the test scene should hold dots the lifter could not lift"


# ----------------------------------------------------------------------------- replay


def test_replay_wrong_or_empty_folders_say_so(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    for folder in (empty, tmp_path):
        p = run_cli("replay", str(folder), env={"XDG_CONFIG_HOME": str(tmp_path / "cfg")})
        assert p.returncode == 1 and "Traceback" not in p.stderr, p.stderr
        assert "is not a capture folder" in p.stderr
    (empty / "camera.json").write_text(json.dumps(Camera.module_ir().to_dict()))
    (empty / "frames").mkdir()
    assert cli.main(["replay", str(empty)]) == 1
    assert "holds no frames" in capsys.readouterr().err


def _good_log(tmp_path: Path, n: int = 12) -> Path:
    port = free_port()
    mod = paired_module(port)
    out = tmp_path / "s.ptlog"
    try:
        assert cli.main(["record", "-o", str(out), "--frames", str(n), "--duration", "10"]) == 0
    finally:
        mod.stop()
    return out


@needs_tracker
def test_replay_reports_a_flipped_bit_and_a_cut_tail(tmp_path, capsys):
    log = _good_log(tmp_path)
    data = bytearray(log.read_bytes())
    flipped = tmp_path / "flipped.ptlog"
    flipped.write_bytes(bytes(data[: len(data) // 2]) + bytes([data[len(data) // 2] ^ 0x10])
                        + bytes(data[len(data) // 2 + 1 :]))  # fmt: skip
    cut = tmp_path / "cut.ptlog"
    cut.write_bytes(bytes(data[:-100]))
    capsys.readouterr()
    assert cli.main(["replay", str(flipped), "--speed", "full", "--print-rate", "0"]) == 1
    out, err = capsys.readouterr()
    assert "replayed 11 frames" in out
    assert "damaged dot log" in err and "--accept-damaged" in err
    assert "failed their CRC" in err or "bytes between messages were skipped" in err
    assert cli.main(["replay", str(cut), "--speed", "full", "--print-rate", "0"]) == 1
    out, err = capsys.readouterr()
    assert "replayed 11 frames" in out and "cut-off message" in err
    assert cli.main(["replay", str(cut), "--speed", "full", "--print-rate", "0",
                     "--accept-damaged"]) == 0  # fmt: skip
    assert "warning:" in capsys.readouterr().err
    assert cli.main(["replay", str(log), "--speed", "full", "--print-rate", "0"]) == 0


@needs_tracker
def test_replay_of_a_folder_with_a_bad_frame_shows_the_daemons_warning(tmp_path, capsys):
    daemon = daemon_or_skip()
    folder = tmp_path / "cap"
    assert cli.main(["simulate", "-o", str(folder), "--frames", "4"]) == 0
    (folder / "frames" / "000001.png").write_bytes(b"not a png")
    capsys.readouterr()
    rc = cli.main(["replay", str(folder), "--daemon", str(daemon), "--speed", "full",
                   "--print-rate", "0"])  # fmt: skip
    out, err = capsys.readouterr()
    assert rc == 1
    assert "patterntrackd:" in err and "000001" in err  # the daemon's own warning, shown
    assert "1 frames could not be read" in err
    assert "replayed 3 of 4 frames" in out
    # Truth is matched by the frame's index in the folder, so skipping frame 1 does not
    # shift the comparison: the errors stay small.
    line = next(ln for ln in out.splitlines() if "position error vs truth" in ln)
    assert float(line.split("median ")[1].split(" mm")[0]) < 50


@needs_tracker
def test_replay_at_recorded_speed_keeps_every_frame(tmp_path, capsys):
    daemon = daemon_or_skip()
    folder = tmp_path / "cap"
    assert cli.main(["simulate", "-o", str(folder), "--frames", "12"]) == 0
    capsys.readouterr()
    assert cli.main(["replay", str(folder), "--daemon", str(daemon), "--print-rate", "0"]) == 0
    out = capsys.readouterr().out
    assert "replayed 12 of 12 frames" in out and "over 12 poses" in out


def test_pacer_does_not_sleep_across_clock_jumps(monkeypatch):
    slept: list[float] = []
    monkeypatch.setattr(replay.time, "sleep", slept.append)
    pacer = replay.Pacer()
    for t in (100.0, 100.033, 5000.0, 5000.033, 40.0):
        pacer.wait(t)
    assert pacer.jumps == 2  # forward by ~4900 s, then backwards
    assert all(s <= 0.034 for s in slept), slept
