"""End to end with the real firmware: patterntrackd (firmware/) reading a simulated capture
folder sends over a real UDP socket and a real pseudo-terminal; the SDK's readers decode
it, sync its clock and configure it with authenticated messages. Skips when
patterntrackd has not been built (scripts/build.sh release)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from patterntrack import wire
from patterntrack.links import AuthenticatedSender, TimeSyncClient, UdpLink

ROOT = Path(__file__).resolve().parents[2]
KEY = bytes(range(7, 39))
MODULE = 0x5054_0000_0000_00A1


def patterntrackd() -> str:
    env = os.environ.get("PT_PATTERNTRACKD")
    names = [env] if env else []
    names += [str(ROOT / "build" / b / "firmware/patterntrackd") for b in ("release", "check")]
    for n in names:
        if n and os.access(n, os.X_OK):
            return n
    pytest.skip("patterntrackd not built (scripts/build.sh release)")


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    binary = patterntrackd()
    out = tmp_path_factory.mktemp("sim") / "capture"
    cli = Path(sys.executable).with_name("patterntrack")
    subprocess.run(
        [str(cli), "simulate", "--frames", "4", "--out", str(out)],
        check=True,
        capture_output=True,
        timeout=120,
    )
    return binary, out


def start(binary, capture_dir, link_spec, tmp_path, key=True, sim=None, extra=None):
    cfg = {"module_id": MODULE} | ({"sim": sim} if sim else {}) | (extra or {})
    if key:
        (tmp_path / "key").write_text(KEY.hex())
        cfg |= {"key_file": str(tmp_path / "key"), "counter_file": str(tmp_path / "counter")}
    (tmp_path / "config.json").write_text(json.dumps(cfg))
    return subprocess.Popen(
        [
            binary,
            "--source",
            f"sim:{capture_dir}",
            "--link",
            link_spec,
            "--config",
            str(tmp_path / "config.json"),
        ],
        stderr=subprocess.PIPE,
        text=True,
    )


def test_firmware_over_udp_frames_time_sync_and_auth(capture, tmp_path):
    binary, capture_dir = capture
    with UdpLink("127.0.0.1", 0, paired={MODULE}) as link:
        p = start(binary, capture_dir, f"udp://127.0.0.1:{link.address[1]}", tmp_path)
        try:
            info = link.wait_for(lambda r: r.type == wire.MsgType.DEVICE_INFO, 10)
            assert info is not None and info.module_id == MODULE
            assert (info.payload.width_px, info.payload.height_px) == (640, 360)
            ts = TimeSyncClient(link, MODULE)
            assert ts.run(6, interval=0.02) >= 4
            # The module and the host share CLOCK_MONOTONIC here: the true offset is 0.
            est = ts.estimate
            assert abs(est.offset_ns) <= est.bound_ns
            frames = []
            deadline = time.monotonic() + 10
            while len(frames) < 4 and time.monotonic() < deadline:
                r = link.recv(1.0)
                if r is not None and r.type == wire.MsgType.DOT_FRAME:
                    frames.append(r)
            assert len(frames) == 4
            for r in frames:
                f = r.payload
                assert f.module_id == MODULE and len(f) > 10
                assert f.pixels.shape == (len(f), 2) and f.points.shape == (len(f), 3)
                assert (f.pixels[:, 0] < 640).all() and (f.pixels[:, 1] < 360).all()
                t, err = ts.frame_time(f)
                assert t <= r.host_rx_ns + err  # exposed before it arrived
            cfg = wire.Config()
            cfg.exposure_us = 900
            cfg.flags = int(wire.ConfigFlags.STREAM_ENABLED)
            assert AuthenticatedSender(link, MODULE, KEY).send(cfg, timeout=3).code == wire.Error.OK
            with pytest.raises(Exception, match="auth_bad_tag"):
                AuthenticatedSender(link, MODULE, bytes(32)).send(cfg, timeout=3)
        finally:
            p.terminate()
            p.communicate(timeout=10)


def test_firmware_sim_streams_from_the_slot_schedules_superframe_start(capture, tmp_path):
    binary, capture_dir = capture
    with UdpLink("127.0.0.1", 0, paired={MODULE}) as link:
        sim = {"fps": 30, "start_with_schedule": True}
        p = start(binary, capture_dir, f"udp://127.0.0.1:{link.address[1]}", tmp_path, sim=sim)
        try:
            assert link.wait_for(lambda r: r.type == wire.MsgType.DEVICE_INFO, 10) is not None
            # No schedule, no stream.
            assert link.wait_for(lambda r: r.type == wire.MsgType.DOT_FRAME, 0.5) is None
            sched = wire.SlotSchedule()
            sched.slot_owner = [MODULE, 0]
            sched.slot_duration_ns = 16_666_667
            sched.capture_slot = 1
            # Same CLOCK_MONOTONIC on both ends here: host time is module time.
            sched.superframe_start_ns = time.monotonic_ns() + 300_000_000
            ack = AuthenticatedSender(link, MODULE, KEY).send(sched, timeout=3)
            assert ack.code == wire.Error.OK
            first = link.wait_for(lambda r: r.type == wire.MsgType.DOT_FRAME, 5)
            assert first is not None
            # The first frame is due at the superframe start and stamped then.
            assert first.payload.sequence == 0
            assert first.payload.exposure_start_ns == sched.superframe_start_ns
            assert first.host_rx_ns >= sched.superframe_start_ns
        finally:
            p.terminate()
            p.communicate(timeout=10)


def test_firmware_capture_plan_applies_only_with_free_running_emitters(capture, tmp_path):
    from patterntrack.links import ModuleRejected

    binary, capture_dir = capture
    plan = wire.CapturePlan("all_except", [1])
    # Paced, waiting for a slot schedule: the daemon applies host changes meanwhile.
    sim = {"fps": 30, "start_with_schedule": True}
    for free_running in (True, False):
        run_dir = tmp_path / ("free" if free_running else "controlled")
        run_dir.mkdir()
        extra = {"lock": {"emitters": "free-running"}} if free_running else None
        with UdpLink("127.0.0.1", 0, paired={MODULE}) as link:
            addr = f"udp://127.0.0.1:{link.address[1]}"
            p = start(binary, capture_dir, addr, run_dir, sim=sim, extra=extra)
            try:
                assert link.wait_for(lambda r: r.type == wire.MsgType.DEVICE_INFO, 10)
                sender = AuthenticatedSender(link, MODULE, KEY)
                if free_running:
                    assert sender.send(plan, timeout=3).code == wire.Error.OK
                    # The controlled-slot schedule is accepted; it steers nothing here,
                    # only its capture slot reaches the frames' slot byte.
                    sched = wire.SlotSchedule()
                    sched.slot_owner, sched.slot_duration_ns = [0, MODULE], 16_666_667
                    sched.capture_slot = 1
                    sched.superframe_start_ns = time.monotonic_ns() + 100_000_000
                    assert sender.send(sched, timeout=3).code == wire.Error.OK
                    f = link.wait_for(lambda r: r.type == wire.MsgType.DOT_FRAME, 5)
                    assert f is not None and f.payload.lock is not None
                    assert f.payload.slot == 1
                else:
                    with pytest.raises(ModuleRejected, match="capture_plan: rejected") as e:
                        sender.send(plan, timeout=3)
                    assert e.value.code == wire.Error.REJECTED
            finally:
                p.terminate()
                _, err = p.communicate(timeout=10)
        if free_running:
            assert "capture plan: all but emitter tracks 1" in err, err
        else:
            assert "capture plan needs lock.emitters" in err, err


def test_firmware_frames_from_an_unpaired_module_are_refused(capture, tmp_path):
    binary, capture_dir = capture
    with UdpLink("127.0.0.1", 0, paired={0x1234}) as link:
        p = start(binary, capture_dir, f"udp://127.0.0.1:{link.address[1]}", tmp_path, key=False)
        try:
            seen = []
            deadline = time.monotonic() + 4
            while time.monotonic() < deadline and link.stats["unpaired_dropped"] < 2:
                r = link.recv(0.5)
                if r is not None:
                    seen.append(r.type)
        finally:
            p.terminate()
            p.communicate(timeout=10)
    assert wire.MsgType.DEVICE_INFO in seen and wire.MsgType.DOT_FRAME not in seen
    assert link.stats["unpaired_dropped"] >= 1


def test_firmware_over_a_pty(capture, tmp_path):
    import tty

    binary, capture_dir = capture
    master, slave = os.openpty()
    path = os.ttyname(slave)
    tty.setraw(slave)
    p = start(binary, capture_dir, f"serial:{path}", tmp_path, key=False)
    d = wire.Deframer()
    msgs = []
    deadline = time.monotonic() + 10
    try:
        while (
            time.monotonic() < deadline and sum(m.type == wire.MsgType.DOT_FRAME for m in msgs) < 3
        ):
            import select

            if select.select([master], [], [], 0.5)[0]:
                for m in d.feed(os.read(master, 65536)):
                    msgs.append(wire.decode(m))
    finally:
        p.terminate()
        p.communicate(timeout=10)
        os.close(master)
        os.close(slave)  # held open so that reads never see a hung-up pty
    frames = [m.payload for m in msgs if m.type == wire.MsgType.DOT_FRAME]
    assert len(frames) >= 3 and all(m.module_id == MODULE for m in msgs)
    assert [f.sequence for f in frames] == sorted(f.sequence for f in frames)
    assert d.crc_errors == 0
