"""`patterntrack record`, `replay` and `track` end to end: a module speaking the real
wire codec over a real UDP socket, the dot log read back, the SDK tracker, the
WebSocket pose server read by a real client, the simulated phone stream; and the real
patterntrackd replaying a capture folder."""

from __future__ import annotations

import json
import socket
import threading
import time

import cv2
import numpy as np
import patterntrack as pt
import pytest
from fake_module import UdpFakeModule, peer_dots
from patterntrack_cli import cli, pairing_store
from patterntrack_cli.recordings import DotLog
from websockets.sync.client import connect

MID = 0x00000000C0FFEE01
KEY = bytes(range(32))
needs_tracker = pytest.mark.skipif(not hasattr(pt, "Tracker"), reason="SDK Tracker not built")


@pytest.fixture(autouse=True)
def config_home(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "cfg"))


def free_port(kind=socket.SOCK_DGRAM) -> int:
    s = socket.socket(socket.AF_INET, kind)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def collect_ws_messages(ws_port: int, got: list, count: int) -> threading.Thread:
    """Starts a thread that connects to the pose server on `ws_port` (retrying for up
    to 20 s while it starts) and appends its first `count` JSON messages to `got`."""

    def client():
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            try:
                with connect(f"ws://127.0.0.1:{ws_port}", open_timeout=1) as ws:
                    while len(got) < count:
                        got.append(json.loads(ws.recv(timeout=10)))
                    return
            except (OSError, TimeoutError):
                time.sleep(0.1)

    th = threading.Thread(target=client, daemon=True)
    th.start()
    return th


def paired_module(port: int, T_phone_ir=None) -> UdpFakeModule:
    rec = {"module_id": f"{MID:016x}", "link": f"udp://127.0.0.1:{port}", "key": KEY.hex(),
           "phone": "iphone-13-pro", "key_id": "test", "verified": True}  # fmt: skip
    if T_phone_ir is not None:
        rec["T_phone_ir"] = T_phone_ir
    pairing_store.save(rec)
    mod = UdpFakeModule(MID, port, key=KEY)
    R, _ = cv2.Rodrigues(np.array([0.05, -0.1, 0.02]))
    mod.truth = (R, np.array([0.12, -0.03, 0.05]))
    mod.frames = [peer_dots(R, mod.truth[1])]
    return mod.start()


def test_record_live_dot_frames_and_read_them_back(tmp_path, capsys):
    port = free_port()
    mod = paired_module(port)
    out = tmp_path / "s.ptlog"
    try:
        rc = cli.main(["record", "-o", str(out), "--frames", "10", "--duration", "10"])
        assert rc == 0, capsys.readouterr().err
    finally:
        mod.stop()
    assert "recorded 10 dot frames" in capsys.readouterr().out
    frames = list(DotLog(out))
    assert len(frames) == 10
    px, pts = mod.frames[0]
    assert all(f.module_id == MID and f.slot == 1 for f in frames)
    assert np.allclose(frames[0].points, pts, atol=2.5e-4)  # 1/4096 m wire quantisation
    assert np.allclose(frames[0].pixels, px, atol=1 / 32)
    seqs = [f.sequence for f in frames]
    assert seqs == sorted(seqs)
    # Refuses to overwrite; unpaired hosts get advice.
    assert cli.main(["record", "-o", str(out), "--frames", "1"]) == 1
    assert "--force" in capsys.readouterr().err


def test_record_without_pairings_and_bad_logs(tmp_path, capsys):
    assert cli.main(["record", "-o", str(tmp_path / "x.ptlog"), "--frames", "1"]) == 1
    assert "no modules are paired" in capsys.readouterr().err
    junk = tmp_path / "junk.ptlog"
    junk.write_bytes(b"hello" * 100)
    assert cli.main(["replay", str(junk), "--speed", "full"]) == 1
    assert "holds no dot frames" in capsys.readouterr().err
    assert cli.main(["replay", str(tmp_path / "none.ptlog")]) == 1
    assert "no such dot log" in capsys.readouterr().err
    assert cli.main(["track", "--no-phone", "--duration", "0.1"]) == 1
    assert "no modules are paired" in capsys.readouterr().err


@needs_tracker
def test_replay_dot_log_finds_the_peer(tmp_path, capsys):
    port = free_port()
    mod = paired_module(port)
    out = tmp_path / "s.ptlog"
    try:
        assert cli.main(["record", "-o", str(out), "--frames", "15", "--duration", "10"]) == 0
    finally:
        mod.stop()
    capsys.readouterr()
    assert cli.main(["replay", str(out), "--speed", "full", "--print-rate", "0"]) == 0
    text = capsys.readouterr().out
    assert "replayed 15 frames" in text and " 15 poses" in text


@needs_tracker
def test_track_serves_poses_in_the_phone_world(tmp_path, capsys):
    from patterntrack_cli.phone_stream import SimulatedPhone

    port, ws_port, phone_port = free_port(), free_port(socket.SOCK_STREAM), free_port()
    T_pi = {"R": np.eye(3).tolist(), "t": [0.03, 0.0, 0.0]}
    mod = paired_module(port, T_phone_ir=T_pi)
    t_wp = np.array([1.0, 2.0, 3.0])
    phone = SimulatedPhone("127.0.0.1", phone_port, t_world_phone=t_wp)
    got: list = []

    th = collect_ws_messages(ws_port, got, 6)
    try:
        rc = cli.main(["track", "--duration", "4", "--port", str(ws_port),
                       "--phone-port", str(phone_port), "--print-rate", "0"])  # fmt: skip
    finally:
        mod.stop()
        phone.close()
        th.join(5)
    assert rc == 0, capsys.readouterr().err
    assert got and got[0]["type"] == "hello"
    poses = [m for m in got if m["type"] == "pose"]
    assert poses, got
    # Every pose names its frame: the IR frame until the phone's world pose is known.
    assert all(p["frame"] in ("module_ir", "phone_world") for p in poses)
    assert poses[-1]["frame"] == "phone_world"
    # Device position = world offset + IR offset + projector pose - projector extrinsic.
    dev = json.loads(pt.data_path("devices.json").read_text())["devices"]["iphone-13-pro"]
    R, t = mod.truth
    expect = t_wp + np.array([0.03, 0, 0]) + t - R @ np.array(dev["T_device_projector"]["t"])
    assert np.linalg.norm(np.array(poses[-1]["position"]) - expect) < 0.01
    # The module was sent the phone's plane as its surface, signed with the pairing key.
    assert any(hasattr(p, "surface_id") for p in mod.applied)
    assert int(pairing_store.counter_path(f"{MID:016x}").read_text()) > 0


def test_record_a_capture_folder_with_the_real_daemon(tmp_path, capsys):
    from test_cli_pair import native_daemon

    daemon = native_daemon()
    if daemon is None:
        pytest.skip("patterntrackd is not built")
    folder = tmp_path / "cap"
    assert cli.main(["simulate", "--out", str(folder), "--frames", "3"]) == 0
    out = tmp_path / "cap.ptlog"
    assert cli.main(["record", "--capture", str(folder), "-o", str(out),
                     "--daemon", str(daemon)]) == 0  # fmt: skip
    assert "recorded 3 dot frames" in capsys.readouterr().out
    frames = list(DotLog(out))
    assert len(frames) == 3 and all(len(f.points) > 20 for f in frames)
    if hasattr(pt, "Tracker"):
        assert cli.main(["replay", str(folder), "--speed", "full", "--daemon", str(daemon)]) == 0
        text = capsys.readouterr().out
        assert "replayed 3 of 3 frames" in text and "position error vs truth" in text


@needs_tracker
def test_python_sdk_example_reads_a_dot_log(tmp_path, capsys):
    import subprocess
    import sys
    from pathlib import Path

    port = free_port()
    mod = paired_module(port)
    out = tmp_path / "s.ptlog"
    try:
        assert cli.main(["record", "-o", str(out), "--frames", "5", "--duration", "10"]) == 0
    finally:
        mod.stop()
    example = Path(__file__).resolve().parents[2] / "host-tools" / "examples" / "sdk_direct.py"
    p = subprocess.run([sys.executable, str(example), "--log", str(out)],
                       capture_output=True, text=True, timeout=60)  # fmt: skip
    assert p.returncode == 0, p.stderr
    assert p.stdout.count("projector at") == 5


@needs_tracker
def test_python_sdk_example_keys_labelled_frames_by_emitter_track(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    from patterntrack import wire

    # A free-running module's frames: emitter 3's caught pulse lights the rows above
    # row 200, emitter 8's the rows below; one unlabelled frame (slot 1) at the end.
    R, _ = cv2.Rodrigues(np.array([0.05, -0.1, 0.02]))
    px, pts = peer_dots(R, np.array([0.12, -0.03, 0.05]))
    log = b""
    for k in range(6):
        lab = wire.LockLabel()
        lab.emitter, lab.emission_index, lab.caught, lab.locked = 3, 4 * k, True, True
        bands = [wire.LockBand(), wire.LockBand()]
        bands[0].first_row_px, bands[0].last_row_px = 0.0, 200.0
        bands[0].emitter, bands[0].emission_index = 3, 4 * k
        bands[1].first_row_px, bands[1].last_row_px = 200.5, 480.0
        bands[1].emitter, bands[1].emission_index = 8, 77
        lab.bands = bands
        fields = {"slot": 1, "exposure_start_ns": int(k * 33.3e6)}
        if k < 5:
            fields["lock"] = lab
        log += wire.encode(MID, wire.make_dot_frame(MID, k, px, pts, **fields))
    out = tmp_path / "free.ptlog"
    out.write_bytes(log)
    example = Path(__file__).resolve().parents[2] / "host-tools" / "examples" / "sdk_direct.py"
    p = subprocess.run([sys.executable, str(example), "--log", str(out)],
                       capture_output=True, text=True, timeout=60)  # fmt: skip
    assert p.returncode == 0, p.stderr
    lines = p.stdout.splitlines()
    assert len(lines) == 6 and all("projector at" in line for line in lines)
    assert all(" emitter 3 frame " in line for line in lines[:5])
    assert " slot 1 frame 5:" in lines[5]
    kept = [int(line.split(" m, ")[1].split()[0]) for line in lines]
    assert max(kept[:5]) < kept[5]  # emitter 8's band left out of the labelled frames
