"""patterntrackd end to end on simulator capture folders: the command line of
firmware/README.md, the jsonl and UDP links, the faults that must not crash it, runs
that deliver nothing (non-zero exit), the auth counter file, the rate-limited log of
refused host messages, and the config table the README and the shipped JSON follow.

The simulator stands in for the camera and the scene here (no Pi, no phone)."""

from __future__ import annotations

import json
import re
import socket
import subprocess
import time

import numpy as np
import pytest
from test_firmware_support import (
    ROOT,
    copy_folder,
    daemon_binary,
    read_jsonl,
    simulate,
    truth,
)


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


def test_link_that_cannot_be_opened_fails_at_start(daemon, folder, tmp_path):
    out = tmp_path / "no" / "such" / "folder" / "dots.jsonl"
    r = run(daemon, "--source", f"file:{folder}", "--link", f"jsonl:{out}", "--once")
    assert r.returncode == 1, r.stderr
    assert "cannot open link jsonl:" in r.stderr and "No such file or directory" in r.stderr
    assert "messages sent" not in r.stderr  # refused before any frame was taken


def _all_bad(folder, tmp_path):
    bad = copy_folder(folder, tmp_path / "allbad")
    for png in (bad / "frames").glob("*[0-9].png"):
        png.write_bytes(png.read_bytes()[:100])
    return bad


def test_folder_whose_every_frame_is_bad_fails(daemon, folder, tmp_path):
    bad = _all_bad(folder, tmp_path)
    out = tmp_path / "dots.jsonl"
    r = run(daemon, "--source", f"file:{bad}", "--link", f"jsonl:{out}", "--once")
    assert r.returncode == 1, r.stderr
    assert r.stderr.count("skipping bad frame") == 3
    assert "every frame of file:" in r.stderr and "is bad" in r.stderr
    assert read_jsonl(out) == []
    # Looping (sim, unpaced): stops after one pass instead of warning forever.
    cfg = tmp_path / "sim.json"
    cfg.write_text(json.dumps({"sim": {"fps": 0}}))
    r = run(daemon, "--source", f"sim:{bad}", "--link", "-", "--config", str(cfg), timeout=20)
    assert r.returncode == 1, r.stderr
    assert "every frame of sim:" in r.stderr


def test_finite_run_that_writes_nothing_fails(daemon, folder):
    # /dev/full opens but every write fails: nothing delivered.
    r = run(daemon, "--source", f"file:{folder}", "--link", "jsonl:/dev/full", "--once")
    assert r.returncode == 1, r.stderr
    assert "nothing delivered" in r.stderr and "wrote none of the 3 frames" in r.stderr


def test_exit_line_warns_with_the_counts_when_frames_were_lost(daemon, folder, tmp_path):
    bad = copy_folder(folder, tmp_path / "bad")
    png = bad / "frames" / "000001.png"
    png.write_bytes(png.read_bytes()[:200])
    cfg = tmp_path / "quiet.json"
    cfg.write_text(json.dumps({"log_level": "warn"}))  # what the host tools run with
    r = run(daemon, "--source", f"file:{bad}", "--link", "-", "--once", "--config", str(cfg))
    assert r.returncode == 0, r.stderr
    assert "warning: skipping bad frame" in r.stderr
    assert re.search(r"warning: stopped: 2 frames, 1 bad, 0 not processed, 1 skipped", r.stderr)


def _paired_config(tmp_path, counter, **extra):
    key = tmp_path / "pairing.key"
    key.write_text("ab" * 32 + "\n")
    cfg = tmp_path / "paired.json"
    cfg.write_text(json.dumps({"key_file": str(key), "counter_file": str(counter), **extra}))
    return cfg, bytes.fromhex("ab" * 32)


@pytest.mark.parametrize(
    "content, why", [(b"", "empty"), (b"12x\n", "garbled"), (b"\x00\xff\x17", "garbled")]
)
def test_unreadable_counter_file_refuses_to_start_unless_reset(
    daemon, folder, tmp_path, content, why
):
    counter = tmp_path / "auth_counter"
    counter.write_bytes(content)
    cfg, _ = _paired_config(tmp_path, counter)
    args = ["--source", f"file:{folder}", "--link", "-", "--once", "--config", str(cfg)]
    r = run(daemon, *args)
    assert r.returncode == 2, r.stderr
    assert f"counter_file {counter}: {why}" in r.stderr
    assert "--reset-auth-counter" in r.stderr
    assert counter.read_bytes() == content  # left for the operator
    r = run(daemon, *args, "--reset-auth-counter")
    assert r.returncode == 0, r.stderr
    assert re.fullmatch(r"retired [0-9a-f]{16}\n", counter.read_text())
    assert "refused until the module is paired again" in r.stderr
    r = run(daemon, *args)  # still retired without the flag: starts, refuses changes
    assert r.returncode == 0, r.stderr
    assert "was retired by a counter reset" in r.stderr


class UdpHost:
    """A host socket the daemon sends to; answers from the daemon's address."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(10)
        self.port = self.sock.getsockname()[1]
        self.module = None

    def wait_module(self, wire):
        while True:
            data, addr = self.sock.recvfrom(65536)
            self.module = addr
            return wire.decode(data)

    def acks(self, wire, count, timeout=10):
        out, deadline = [], time.monotonic() + timeout
        while len(out) < count and time.monotonic() < deadline:
            try:
                msg = wire.decode(self.sock.recvfrom(65536)[0])
            except (socket.timeout, wire.WireError):
                continue
            if isinstance(msg.payload, wire.Ack):
                out.append(msg.payload)
        return out


def _module(daemon, folder, host, cfg):
    args = ["--source", f"sim:{folder}", "--link", f"udp://127.0.0.1:{host.port}", "--config"]
    return subprocess.Popen(
        [str(daemon), *args, str(cfg)], stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True
    )


def _stop(proc):
    proc.terminate()
    _, err = proc.communicate(timeout=20)
    return proc.returncode, err


def test_host_change_whose_counter_cannot_be_stored_is_refused(daemon, folder, tmp_path):
    wire = pytest.importorskip("patterntrack.wire")
    counter = tmp_path / "missing-folder" / "auth_counter"
    cfg, key = _paired_config(tmp_path, counter, module_id=0x51, sim={"fps": 10})
    host = UdpHost()
    proc = _module(daemon, folder, host, cfg)
    try:
        host.wait_module(wire)
        signer = wire.AuthSigner(key, 1000)
        msg = signer.encode(0x51, wire.Config())
        host.sock.sendto(msg, host.module)
        (ack,) = host.acks(wire, 1)
        assert ack.code == wire.Error.REJECTED and ack.ref == 1000
        counter.parent.mkdir()  # writable now: the same message is accepted
        host.sock.sendto(msg, host.module)
        (ack,) = host.acks(wire, 1)
        assert ack.code == wire.Error.OK
        assert counter.read_text() == "1000\n"
        host.sock.sendto(msg, host.module)  # and its replay is refused
        (ack,) = host.acks(wire, 1)
        assert ack.code == wire.Error.AUTH_REPLAY
    finally:
        code, err = _stop(proc)
    assert code == 0, err
    assert "cannot be made durable" in err and str(counter.parent) in err


def test_refused_host_messages_are_logged_at_a_bounded_rate(daemon, folder, tmp_path):
    wire = pytest.importorskip("patterntrack.wire")
    cfg = tmp_path / "m.json"
    cfg.write_text(json.dumps({"module_id": 0x52, "sim": {"fps": 10}}))
    host = UdpHost()
    proc = _module(daemon, folder, host, cfg)
    try:
        host.wait_module(wire)
        unsigned = wire.encode(0x52, wire.Config())
        for i in range(6000):
            host.sock.sendto(b"PT\x01garbage" if i % 2 else unsigned, host.module)
            if i % 500 == 499:
                time.sleep(0.02)  # let the module's socket drain
        time.sleep(0.5)
    finally:
        code, err = _stop(proc)
    assert code == 0, err
    lines = err.splitlines()
    summaries = [x for x in lines if "suppressed" in x]
    full = [x for x in lines if ("undecodable host message" in x or "not paired" in x)]
    full = [x for x in full if x not in summaries]
    assert len(full) == 10, err[-2000:]  # 5 of each kind in the 10 s interval
    assert len(summaries) == 1, err[-2000:]
    held = int(re.search(r"suppressed (\d+) similar messages", summaries[0]).group(1))
    # The module's socket may drop some of the flood (a loaded machine); every one it
    # took is either one of the 10 lines or in the count (the C++ test checks exact counts).
    assert 500 < held <= 5990


def test_free_running_lock_labels_capture_folder_frames(daemon, folder, tmp_path):
    # A capture folder cannot be steered: every frame still carries the lock's
    # label (sweeping: emitter 0), on the jsonl link and on the wire (version 2).
    cfg = tmp_path / "lock.json"
    cfg.write_text(json.dumps({"lock": {"emitters": "free-running"}}))
    out = tmp_path / "dots.jsonl"
    r = run(daemon, "--source", f"file:{folder}", "--link", f"jsonl:{out}", "--once",
            "--config", str(cfg))  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "labels only" in r.stderr
    frames = [j for j in read_jsonl(out) if j["type"] == "dot_frame"]
    assert len(frames) == 3
    for f in frames:
        assert f["lock"]["emitter"] == 0 and not f["lock"]["caught"]
        rows = [b["first_row"] for b in f["lock"]["bands"]]
        assert rows == sorted(rows)
    bad = tmp_path / "bad.json"
    bad.write_text(
        json.dumps({"slot_clock": {"mode": "phase_lock"}, "lock": {"emitters": "free-running"}})
    )
    r = run(daemon, "--source", f"file:{folder}", "--link", f"jsonl:{out}", "--once",
            "--config", str(bad))  # fmt: skip
    assert r.returncode == 2 and "slot_clock.mode" in r.stderr


def test_config_table_is_the_readme_table_and_the_shipped_json_has_every_key(daemon):
    r = run(daemon, "--print-config-table")
    assert r.returncode == 0, r.stderr
    table = r.stdout.strip().splitlines()
    assert len(table) > 50
    readme = (ROOT / "firmware" / "README.md").read_text().splitlines()
    start = readme.index(table[0])
    assert readme[start : start + len(table)] == table, "README config table differs"
    shipped = json.loads((ROOT / "firmware" / "system" / "patterntrackd.json").read_text())

    def keys(obj, prefix=""):
        for k, v in obj.items():
            if isinstance(v, dict) and k != "plane":
                yield from keys(v, f"{prefix}{k}.")
            else:
                yield f"{prefix}{k}"

    in_table = [row.split("|")[1].strip().strip("`") for row in table[2:]]
    assert sorted(keys(shipped)) == sorted(in_table)
