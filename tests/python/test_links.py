"""UDP link reader over a real socket: Python and C++ (pt_wire_module) senders, the paired
filter, two modules at once, reconnection, time sync and authenticated messages."""

from __future__ import annotations

import os
import socket
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from patterntrack import wire
from patterntrack.links import AuthenticatedSender, ModuleRejected, TimeSyncClient, UdpLink

ROOT = Path(__file__).resolve().parents[2]
KEY = bytes(range(100, 132))


def module_tool() -> str:
    """The C++ module end of the protocol (sdk/wire/tools/pt_wire_module.cpp)."""
    env = os.environ.get("PT_WIRE_MODULE")
    names = [env] if env else []
    names += [str(ROOT / "build" / b / "sdk/wire/pt_wire_module") for b in ("release", "check")]
    for n in names:
        if n and os.access(n, os.X_OK):
            return n
    pytest.skip("pt_wire_module not built (scripts/build.sh release)")


def expected_dots(seq: int, n: int):
    """The formula pt_wire_module uses for dot i of frame seq (synth_dot)."""
    i = np.arange(n)
    px = np.column_stack([(37 * i + seq % 100) % 640 + 0.25, (11 * i) % 360 + 0.5])
    pts = np.column_stack(
        [0.01 * i - 0.7, 0.005 * i - 0.3, np.full(n, 1.0 + 0.01 * (seq % 100))]
    ).astype(np.float32)
    return px, pts.astype(np.float64), 100.0 + i, 1 + i % 50


def check_frame(frame: wire.DotFrame, n: int) -> None:
    px, pts, intensity, area = expected_dots(frame.sequence, n)
    assert len(frame) == n
    assert np.array_equal(frame.pixels, px)  # exact on the 1/32 px grid
    assert np.abs(frame.points - pts).max() <= 1 / 8192 + 1e-6
    assert np.all(np.abs(frame.intensity - intensity) <= 0.045 * (intensity + 1))
    assert np.array_equal(frame.area, area)
    assert np.all(frame.quality == int(wire.DotQuality.LIFTED))


def run_tool(port: int, module_id: int, *args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [module_tool(), "--link", f"udp://127.0.0.1:{port}", "--module-id", str(module_id), *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def frame_bytes(module_id: int, seq: int, n: int = 3) -> bytes:
    f = wire.make_dot_frame(module_id, seq, pixels=np.full((n, 2), 5.0), points=np.ones((n, 3)))
    return wire.encode(module_id, f)


def test_udp_paired_filter_and_discovery():
    with (
        UdpLink("127.0.0.1", 0, paired={0xA}) as link,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx,
    ):
        dev = wire.DeviceInfo()
        dev.camera_model = "x"
        for data in (
            frame_bytes(0xA, 1),
            frame_bytes(0xB, 1),  # not paired: dropped
            wire.encode(0xB, dev),  # device info passes: discovery
            b"not a message",
            frame_bytes(0xA, 2),
        ):
            tx.sendto(data, link.address)
        got = []
        while (r := link.recv(0.5)) is not None:
            got.append((r.module_id, wire.type_name(r.type)))
        assert got == [(0xA, "dot_frame"), (0xB, "device_info"), (0xA, "dot_frame")]
        assert link.stats["unpaired_dropped"] == 1
        assert link.stats["decode_errors"] == 1


def test_udp_accept_any_and_spoofed_id_from_a_second_address():
    with UdpLink("127.0.0.1", 0, accept_any=True, stale_after=5) as link:
        a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        a.sendto(frame_bytes(7, 1), link.address)
        assert link.recv(1).module_id == 7
        b.sendto(frame_bytes(7, 99), link.address)  # same id, other sender, while 7 is live
        a.sendto(frame_bytes(7, 2), link.address)
        r = link.recv(1)
        assert r.payload.sequence == 2 and r.source[1] == a.getsockname()[1]
        assert link.recv(0.2) is None
        assert link.stats["address_conflicts"] == 1
        a.close()
        b.close()


def test_udp_counts_the_datagrams_its_full_socket_dropped():
    # A receive buffer of a few datagrams, a burst far beyond it and nobody reading:
    # every datagram sent is either received or counted as dropped, none vanishes.
    with UdpLink("127.0.0.1", 0, accept_any=True, receive_buffer=4096) as link:
        assert link.receive_buffer < 64 << 10
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sent = 500
        for seq in range(sent):
            tx.sendto(frame_bytes(7, seq), link.address)
        received = 0
        while link.recv(0.2) is not None:
            received += 1
        tx.sendto(frame_bytes(7, sent), link.address)  # carries the final drop count
        assert link.recv(1).payload.sequence == sent
        tx.close()
    assert link.stats["socket_drops"] > 0
    assert received + link.stats["socket_drops"] == sent


def test_cpp_module_frames_over_udp_two_modules_never_mix():
    with UdpLink("127.0.0.1", 0, paired={0x11, 0x22}) as link:
        port = link.address[1]
        p1 = run_tool(port, 0x11, "--frames", "20", "--dots", "144", "--period-ms", "5")
        p2 = run_tool(
            port, 0x22, "--frames", "20", "--dots", "144", "--period-ms", "5", "--first-seq", "5000"
        )
        seqs: dict[int, list[int]] = {0x11: [], 0x22: []}
        sessions: dict[int, set[int]] = {0x11: set(), 0x22: set()}
        infos = set()
        deadline = time.monotonic() + 20
        while sum(map(len, seqs.values())) < 40 and time.monotonic() < deadline:
            r = link.recv(1.0)
            if r is None:
                continue
            if r.type == wire.MsgType.DEVICE_INFO:
                infos.add(r.module_id)
                assert r.payload.camera_model == "pt_wire_module"
                continue
            assert r.type == wire.MsgType.DOT_FRAME
            assert r.payload.module_id == r.module_id
            check_frame(r.payload, 144)
            seqs[r.module_id].append(r.payload.sequence)
            sessions[r.module_id].add(r.session)
        assert p1.wait(10) == 0 and p2.wait(10) == 0
        assert seqs[0x11] == list(range(20))
        assert seqs[0x22] == list(range(5000, 5020))
        assert len(sessions[0x11]) == len(sessions[0x22]) == 1
        assert sessions[0x11] != sessions[0x22]
        assert infos == {0x11, 0x22}


def test_cpp_module_goes_away_and_comes_back_on_a_new_port():
    with UdpLink("127.0.0.1", 0, paired={0x33}, stale_after=0.3) as link:
        port = link.address[1]
        first = run_tool(port, 0x33, "--frames", "3", "--period-ms", "5")
        got = [r for r in link.frames(1.0)]
        assert first.wait(10) == 0
        time.sleep(0.5)  # silent longer than stale_after: the module is gone
        second = run_tool(port, 0x33, "--frames", "3", "--period-ms", "5", "--first-seq", "100")
        got += [r for r in link.frames(1.0)]
        assert second.wait(10) == 0
        assert [r.payload.sequence for r in got] == [0, 1, 2, 100, 101, 102]
        assert got[0].source != got[3].source
        assert got[0].session != got[3].session
        assert link.module_address(0x33) == got[3].source  # replies go to the new port


def test_time_sync_and_authenticated_config_with_the_cpp_module():
    offset = 7_000_000_000  # module clock runs 7 s ahead of the host's CLOCK_MONOTONIC
    with UdpLink("127.0.0.1", 0, paired={0x44}) as link:
        tool = run_tool(
            link.address[1],
            0x44,
            "--frames",
            "1",
            "--listen-ms",
            "4000",
            "--key",
            KEY.hex(),
            "--clock-offset-ns",
            str(offset),
        )
        assert link.wait_for(lambda r: r.type == wire.MsgType.DEVICE_INFO, 5) is not None

        ts = TimeSyncClient(link, 0x44)
        assert ts.run(12, interval=0.01) >= 10
        est = ts.estimate
        assert est.valid and est.samples >= 3
        host = time.monotonic_ns()
        back, err = ts.to_host(host + offset)
        assert abs(back - host) <= err
        assert err < 1e9
        frame = link.wait_for(lambda r: r.type == wire.MsgType.DOT_FRAME, 2)
        t, e = ts.frame_time(frame.payload)
        assert abs(t - (frame.payload.exposure_start_ns - offset)) <= e

        cfg = wire.Config()
        cfg.exposure_us = 650
        sender = AuthenticatedSender(link, 0x44, KEY)
        ack = sender.send(cfg)
        assert ack.code == wire.Error.OK and ack.acked_type == wire.MsgType.CONFIG
        # The same bytes again are a replay.
        data, counter = sender.sign(cfg)

        def ack_of(c):
            return link.wait_for(lambda m: m.type == wire.MsgType.ACK and m.payload.ref == c, 2)

        link.send(data, 0x44)
        assert ack_of(counter).payload.code == wire.Error.OK
        link.send(data, 0x44)
        assert ack_of(counter).payload.code == wire.Error.AUTH_REPLAY
        assert sender.send(cfg).code == wire.Error.OK
        # A wrong key and a missing tag are refused.
        with pytest.raises(ModuleRejected) as e:
            AuthenticatedSender(link, 0x44, bytes(32)).send(cfg)
        assert e.value.code == wire.Error.AUTH_BAD_TAG
        link.send(wire.encode(0x44, cfg), 0x44)
        r = link.wait_for(lambda m: m.type == wire.MsgType.ACK and m.payload.ref == 0, 2)
        assert r.payload.code == wire.Error.AUTH_MISSING
        tool.terminate()
        out, _ = tool.communicate(5)
    assert "host config: ok" in out and "host config: auth_replay" in out


def test_sender_refuses_messages_that_need_no_auth_and_counters_persist(tmp_path):
    with UdpLink("127.0.0.1", 0) as link:
        s = AuthenticatedSender(link, 1, KEY, counter_file=tmp_path / "counter")
        with pytest.raises(ValueError, match="not a message that changes"):
            s.send(wire.TimeSyncRequest(1, 2))
        _, c1 = s.sign(wire.Config())
        again = AuthenticatedSender(link, 1, KEY, counter_file=tmp_path / "counter")
        _, c2 = again.sign(wire.Config())
        assert c2 > c1
        with pytest.raises(ValueError, match="not been heard"):
            link.send(b"x", 99)
