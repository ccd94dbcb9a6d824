"""`patterntrack demo`: the slot scene the simulator renders, child-process hygiene,
the missing-firmware message, and a short end-to-end run over real UDP."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from patterntrack.capture import Capture, truth_peers
from patterntrack.slots import SlotSchedule
from patterntrack_cli import demo
from patterntrack_cli.cli import main

REPO = Path(__file__).resolve().parents[2]
FIRMWARE = REPO / "build" / "release" / "firmware" / "patterntrackd"


def _schedule(slots_of: list[int]) -> SlotSchedule:
    n = len(slots_of)
    return SlotSchedule(n, 1 / 30 / n, {demo.module_id(i): s for i, s in enumerate(slots_of)})


def test_clean_superframe_captures_each_peer_once():
    caps = demo.superframe_captures(_schedule([1, 0, 2]), 4, 3, own_slot_too=False)
    for m, cl in caps.items():
        seen = sorted(e for c in cl for e in c.emitters)
        assert seen == sorted(set(range(3)) - {m})
        assert all(c.superframe == 4 and len(c.emitters) == 1 for c in cl)
        times = [c.time_s for c in cl]
        assert times == sorted(times) and 4 / 30 <= times[0] < 5 / 30


def test_phone_streams_move_like_the_phones_in_worlds_of_their_own():
    from patterntrack.rigid_motion import rotation_angle
    from patterntrack_cli.demo.phone_apps import PhoneApps
    from patterntrack_cli.session import se3

    apps = PhoneApps(3, seed=5, t0=2.0)

    def relative(Ti, Tj):
        return np.linalg.inv(Ti) @ Tj

    for p in range(3):
        # Over 0.5 s (15 samples) the stream's own motion is the phone's true motion,
        # to within the AR jitter and drift; the AR world's origin cancels.
        (ta, A), (tb, B) = apps.sample(p, 3), apps.sample(p, 18)
        Pa = demo.projector_pose(p, 3, 2.0 + ta, 5)
        Pb = demo.projector_pose(p, 3, 2.0 + tb, 5)
        M, M_true = relative(A, B), relative(se3(Pa.R, Pa.t), se3(Pb.R, Pb.t))
        assert np.linalg.norm(M[:3, 3] - M_true[:3, 3]) < 0.015
        assert np.degrees(rotation_angle(M[:3, :3].T @ M_true[:3, :3])) < 0.6
        # ... while the world pose itself is far from the table frame's (its own origin).
        assert np.linalg.norm(A[:3, 3] - Pa.t) > 0.05
    # Fed up to a time, the host has every phone's samples up to it, once each.
    fed = []

    class Names:
        def add_phone(self, name, t, T):
            fed.append((name, t))

    apps.feed_until(Names(), 0.1)
    apps.feed_until(Names(), 0.1)
    assert len(fed) == 3 * 4 and max(t for _, t in fed) == pytest.approx(0.1)
    assert {name for name, _ in fed} == {"phone-A", "phone-B", "phone-C"}


def test_shared_slot_renders_both_patterns(tmp_path):
    # Phones A and B share slot 0, C is alone in slot 1; A's module looks in both.
    sched = _schedule([0, 0, 1])
    caps = demo.superframe_captures(sched, 0, 3, own_slot_too=True)
    a = caps[0]
    assert [c.emitters for c in a] == [(0, 1), (2,)]
    folder = tmp_path / "a"
    job = {
        "module": 0,
        "n": 3,
        "seed": 3,
        "folder": str(folder),
        "captures": [c.__dict__ for c in a],
    }
    assert demo.render_stream(job) == 2
    frames = list(Capture(folder))
    roles0 = sorted(p.role for p in truth_peers(frames[0].meta))
    roles1 = sorted(p.role for p in truth_peers(frames[1].meta))
    assert roles0 == ["collision", "own"]  # its own pattern plus B's: a visible collision
    assert roles1 == ["peer"]
    peer = truth_peers(frames[1].meta)[0]
    assert peer.id == demo.device_name(2) and len(peer.ids) >= 20
    # The rendered image really holds both patterns' energy in the shared slot.
    assert all(len(p.ids) >= 20 for p in truth_peers(frames[0].meta))


def test_phones_see_each_other_on_the_table():
    import patterntrack as pt
    from patterntrack.sim.geometry import visible_dots
    from patterntrack.sim.scenes import SceneOptions
    from patterntrack.sim.study import surface_geometry

    model = pt.PatternModel.builtin("iphone-lidar")
    cam = SceneOptions().camera()
    table = surface_geometry(demo.SURFACE)
    for n in (2, 8):
        for t in np.linspace(0, 20, 9):
            for m in range(n):
                for p in range(n):
                    if m == p:
                        continue
                    vis = visible_dots(
                        model,
                        demo.projector_pose(p, n, t, 1),
                        table,
                        demo.viewer_pose(m, n, t, 1),
                        cam,
                    )
                    assert len(vis) >= 20, (n, t, m, p)


def test_missing_firmware_says_how_to_build_it(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("PATTERNTRACKD", raising=False)
    rc = main(["demo", "--firmware", str(tmp_path / "nope"), "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 1 and "make demo" in err and "patterntrackd" in err


def test_process_cpu_time_from_proc():
    busy = time.process_time()
    while time.process_time() - busy < 0.05:
        pass
    # The same quantity as process_time (user + system, all threads), in 10 ms ticks.
    assert abs(demo.process_cpu_s(os.getpid()) - time.process_time()) < 0.03
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    assert demo.process_cpu_s(child.pid) is None  # reaped: gone


def test_frames_lost_are_the_sequence_gaps_within_the_window():
    seqs = {
        0: [(1.0, 0), (1.1, 1), (1.2, 4), (1.3, 5), (2.5, 9)],  # 2 lost inside, 3 after
        1: [(1.05, 7), (1.15, 8), (1.25, 10)],  # arrival order need not be sequence order
    }
    assert demo.lost_in(seqs, (1.0, 1.3)) == 2 + 1
    assert demo.lost_in(seqs, (0.0, 3.0)) == 2 + 3 + 1
    assert demo.lost_in(seqs, (5.0, 6.0)) == 0


def _dot_frame_datagram(module_id: int, sequence: int) -> bytes:
    from patterntrack import wire

    frame = wire.DotFrame()
    frame.sequence = sequence
    return wire.encode(module_id, frame)


def test_host_takes_dot_frames_off_its_socket_and_counts_bad_datagrams():
    host = demo.Host(2, {})
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for seq in range(5):
            tx.sendto(_dot_frame_datagram(0x77, seq), ("127.0.0.1", host.port))
        tx.sendto(b"not a wire message", ("127.0.0.1", host.port))
        got = [(mid, fr.sequence) for mid, fr, _ in host.poll(0.5)]
        assert got == [(0x77, s) for s in range(5)]
        assert host.decode_errors == 1
        assert host.addr[0x77] == ("127.0.0.1", tx.getsockname()[1])  # answers go back there
    finally:
        tx.close()
        host.close()
    assert not host.receiver.is_alive()  # close leaves no thread behind


def test_host_counts_every_datagram_its_full_socket_dropped(monkeypatch):
    # A receive buffer of a few datagrams and a burst far beyond it: each datagram
    # sent is either taken or counted as dropped by the kernel, none vanishes.
    # The host's receive thread is held until the burst is sent, so the buffer fills
    # however fast the machine drains it.
    from patterntrack.links.udp import UdpLink

    burst_sent = threading.Event()
    read_units = UdpLink.read_units

    def held_read_units(self, timeout):
        return read_units(self, timeout) if burst_sent.wait(timeout) else []

    monkeypatch.setattr(UdpLink, "read_units", held_read_units)
    monkeypatch.setattr(demo, "HOST_RCVBUF_BYTES", 4096)
    host = demo.Host(2, {})
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sent = 3000
    try:
        data = [_dot_frame_datagram(0x77, seq) for seq in range(sent)]
        for d in data:
            tx.sendto(d, ("127.0.0.1", host.port))
        burst_sent.set()
        time.sleep(0.2)  # the buffer empties; the next datagram carries the drop count
        tx.sendto(_dot_frame_datagram(0x77, sent), ("127.0.0.1", host.port))
        sent += 1
        taken = sum(1 for _ in host.poll(1.0))
    finally:
        tx.close()
        host.close()
    assert host.receive_buffer < 64 << 10
    assert host.socket_drops > 0
    assert taken + host.socket_drops == sent


def test_bad_arguments_are_rejected(capsys):
    assert main(["demo", "--devices", "9"]) == 1
    assert "--devices" in capsys.readouterr().err


@pytest.mark.skipif(not FIRMWARE.is_file(), reason="needs the release build of patterntrackd")
def test_short_demo_end_to_end_leaves_nothing_running(tmp_path):
    out = tmp_path / "demo"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    cmd = [sys.executable, "-m", "patterntrack_cli.cli", "demo", "--seconds", "1.5"]
    cmd += ["--emitters", "controlled-slots"]
    cmd += ["--out", str(out), "--firmware", str(FIRMWARE)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=240, env=env)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert "schedule collision-free" in r.stdout
    assert "each module saw each peer: yes" in r.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert summary["source"] == "simulator"
    # The demo's phones obey the host's slots: two slots of 1/60 s in a 30 Hz superframe.
    assert summary["emitters"] == "controlled-slots"
    timing = summary["emitter_timing"]
    assert timing["superframe_hz"] == 30 and timing["slots_per_superframe"] == 2
    assert timing["slot_ms"] == pytest.approx(1000 / 60) and timing["pulse_ms"] > 0
    assert "emitters: controlled-slots" in r.stdout
    assert set(summary["pairs"]) >= {"phone-A->phone-B", "phone-B->phone-A"}
    for pair in ("phone-A->phone-B", "phone-B->phone-A"):
        assert summary["pairs"][pair]["frames"] > 0
    assert summary["latency_ms"] is None or summary["latency_ms"]["median"] > 0
    rt = summary["real_time"]  # every rendered frame is either tracked or counted lost
    assert rt["rendered"] == 2 * 45 and rt["tracked"] + rt["lost"] == rt["rendered"]
    assert rt["tracked"] == sum(summary["pairs"][p]["frames"] for p in summary["pairs"])
    assert 0 <= rt["dropped_by_host_socket"] <= rt["lost"]
    assert "real time:" in r.stdout
    assert (out / "demo.png").read_bytes()[:4] == b"\x89PNG"
    # No patterntrackd left behind (the children were this test's grandchildren).
    ps = subprocess.run(["ps", "-eo", "args"], capture_output=True, text=True).stdout
    assert "patterntrack-demo-" not in ps


@pytest.mark.skipif(not FIRMWARE.is_file(), reason="needs the release build of patterntrackd")
def test_bench_reports_throughput_against_real_time(tmp_path):
    # Unpaced modules (decoding their folders ahead, below the host's priority).
    out = tmp_path / "bench"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    cmd = [sys.executable, "-m", "patterntrack_cli.cli", "demo", "--seconds", "0.5", "--bench"]
    cmd += ["--emitters", "controlled-slots"]
    cmd += ["--out", str(out), "--firmware", str(FIRMWARE)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=240, env=env)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert "frames/s in all" in r.stdout and "slowest peer" in r.stdout
    bench = json.loads((out / "summary.json").read_text())["bench"]
    assert bench["needed_frames_per_s"] == 60  # 30 FPS x 2 modules x 1 peer each
    # The modules loop over their 15 superframes (each module sees its peer once in
    # each) until both have streamed for the measured window.
    assert bench["frames"] > 30
    assert bench["frames_per_s"] > 0 and bench["slowest_peer_fps"] > 0
    # The window closes at the first module's last frame: on a loaded machine a module
    # can stall near the end, so only its bounds are asserted, not its length.
    assert 0 < bench["steady_s"] <= bench["span_s"]
    assert bench["steady_frames_per_s"] > 0 and bench["steady_slowest_peer_fps"] > 0
    # CPU per frame from /proc, counted from each module's first frame.
    assert 0 < bench["module_cpu_ms_per_frame"] < 1000 and bench["host_cpu_ms_per_frame"] > 0
    assert "CPU per dot frame: modules" in r.stdout
    assert "latency (module exposure timestamp -> pose on host" in r.stdout


@pytest.mark.skipif(not FIRMWARE.is_file(), reason="needs the release build of patterntrackd")
def test_free_running_phones_are_locked_on_tracked_and_named(tmp_path):
    # The default run: real patterntrackd processes on the emissions: source, their
    # passive locks steering the simulated IMX296 triggers; the host poses the chosen
    # emission of each frame and names each emitter track from the phones' AR streams.
    out = tmp_path / "free"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    cmd = [sys.executable, "-m", "patterntrack_cli.cli", "demo", "--seconds", "6"]
    cmd += ["--out", str(out), "--firmware", str(FIRMWARE)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=400, env=env)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["emitters"] == "free-running" and "emitters: free-running" in r.stdout
    timing = summary["emitter_timing"]
    assert timing["phase_timing"] == "one-phase-per-cycle"
    assert timing["camera"] == "imx296-trigger"
    assert timing["peer_identity"].startswith("motion consistency")
    assert set(timing["phones"]) == {"phone-A", "phone-B"}
    for ph in timing["phones"].values():
        assert abs(ph["clock_offset_ppm"]) <= 50
        assert ph["period_ms"] == pytest.approx(1000 / 60, rel=1e-4)
    for name, m in summary["modules"].items():
        # Locked (ten locked frames in a row; with its own phone's LiDAR in view too, a
        # module can take up to 1.8 s here), labelled, and its emitter track is its peer.
        assert m["lock_s"] is not None and m["lock_s"] < 3.0, (name, m)
        assert m["timed_frames"] >= 20, (name, m)
        # One module of this scene loses up to half its frames once locked, for a cause
        # not yet found (docs/demo.md, "The default: free-running phones").
        assert m["posed_share_after_lock"] >= 0.3, (name, m)
        peer = "phone-B" if name == "phone-A" else "phone-A"
        main = max(m["emitter_tracks"].values(), key=lambda tr: sum(tr["truth"].values()))
        votes = main["truth"]
        assert votes.get(peer, 0) >= 0.95 * sum(votes.values()), (name, m["emitter_tracks"])
        # Its own phone's LiDAR is named, and left out by a capture plan.
        tracks = m["emitter_tracks"].values()
        own = [tr for tr in tracks if max(tr["truth"], key=tr["truth"].get) == name]
        assert all(tr["named"] == name and tr["named_after_s"] < 3.0 for tr in own), own
        assert m["capture_plans_applied"] >= (1 if own else 0), (name, m)
        # No track is ever given a wrong name.
        assert all(tr["named_wrong"] == 0 for tr in m["emitter_tracks"].values()), m
        # Frames without a pose are counted by cause, not one key per frame's figures.
        assert all(not any(c.isdigit() for c in why) for why in m["no_pose"]), m["no_pose"]
    assert max(m["posed_share_after_lock"] for m in summary["modules"].values()) >= 0.8
    # Peers are named from their motion alone once it has told the phones apart (a
    # track that spent its first seconds on the roll twin may still be unnamed): a
    # name is right when given, and an unnamed track says why.
    for m in summary["modules"].values():
        for tr in m["emitter_tracks"].values():
            assert tr["named"] is not None or tr["identifier"]["reason"], tr
    for pair in ("phone-A->phone-B", "phone-B->phone-A"):
        st = summary["pairs"][pair]
        assert st["frames"] >= 30 and st["pos_cm_median"] < 2.0, (pair, st)
    assert (out / "demo.png").read_bytes()[:4] == b"\x89PNG"
    ps = subprocess.run(["ps", "-eo", "args"], capture_output=True, text=True).stdout
    assert "patterntrack-demo-" not in ps


def test_free_running_options_are_checked(capsys):
    assert main(["demo", "--bench"]) == 1  # free-running by default
    assert "--emitters controlled-slots" in capsys.readouterr().err


def test_an_emitter_tracks_identity_line_says_what_the_host_made_of_it():
    from patterntrack_cli.demo.command import describe_identity

    def track(named, reason="", wrong=0):
        ident = {"motions": 5, "mean_cost": 1.0, "margin": 30.0, "reason": reason}
        return {"truth": {"phone-B": 40, "phone-C": 2}, "identifier": ident, "poses": 42,
                "named_poses": 20 if named else 0, "named_wrong": wrong,
                "named_after_s": 2.1 if named else None, "named": named}  # fmt: skip

    assert describe_identity(track("phone-B")).startswith("named phone-B (right) 2.1 s")
    assert "WRONG, it is phone-B" in describe_identity(track("phone-C", wrong=20))
    assert "no phone moves like" in describe_identity(track(None, "no phone moves like this"))
    # Named by the identifier only after the run's last pose: said so, not left blank.
    assert "told only after its last pose" in describe_identity(track(None))
