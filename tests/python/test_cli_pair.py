"""`patterntrack pair` / `unpair` against a module speaking the real wire codec over a
real UDP socket and a real pseudo-terminal (serial gadget), and against the real
patterntrackd when it is built."""

from __future__ import annotations

import json
import os
import socket
import stat

import pytest
from fake_module import PtyFakeModule, UdpFakeModule
from patterntrack_cli import cli, pairing_store

MID = 0x00000000C0FFEE01


@pytest.fixture(autouse=True)
def config_home(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "cfg"))
    return tmp_path / "cfg"


def free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def read_key(path):
    return bytes.fromhex(path.read_text().strip())


def test_pair_over_udp_key_out_then_verify(tmp_path, capsys):
    port = free_udp_port()
    mod = UdpFakeModule(MID, port).start()
    try:
        key_file = tmp_path / "pairing.key"
        rc = cli.main(["pair", "--phone", "iphone-13-pro", "--link", f"udp://127.0.0.1:{port}",
                       "--key-out", str(key_file), "--timeout", "2"])  # fmt: skip
        out = capsys.readouterr()
        assert rc == 0, out.err
        # The status names the module (its device info may have gone before we listened).
        assert "found 00000000c0ffee01, " in out.out
        assert "not paired, 30.0 fps, at 127.0.0.1:" in out.out
        assert stat.S_IMODE(os.stat(key_file).st_mode) == 0o600
        rec = pairing_store.load("00000000c0ffee01")
        assert rec["phone"] == "iphone-13-pro" and rec["pattern"] == "iphone-lidar"
        assert rec["verified"] is False and bytes.fromhex(rec["key"]) == read_key(key_file)
        path = pairing_store.record_path("00000000c0ffee01")
        assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
        assert stat.S_IMODE(os.stat(path.parent).st_mode) == 0o700

        # Before the module has the key, verification fails and says what to do.
        rc = cli.main(["pair", "--verify", "c0ffee01", "--timeout", "2"])
        err = capsys.readouterr().err
        assert rc == 1 and "no pairing key" in err
        assert pairing_store.load("00000000c0ffee01")["verified"] is False

        mod.set_key(read_key(key_file))  # the user installs the key, restarts the daemon
        assert cli.main(["pair", "--verify", "c0ffee01", "--timeout", "2"]) == 0
        rec = pairing_store.load("00000000c0ffee01")
        assert rec["verified"] is True and rec["last_counter"] > 0
        assert len(mod.applied) == 1  # the signed config was applied once
        assert "c0ffee01" in capsys.readouterr().out

        assert cli.main(["pair", "--list"]) == 0
        assert "00000000c0ffee01  phone iphone-13-pro" in capsys.readouterr().out
    finally:
        mod.stop()


def test_wrong_key_is_refused_and_nothing_changes(tmp_path, capsys):
    port = free_udp_port()
    mod = UdpFakeModule(MID, port, key=b"\x11" * 32).start()
    try:
        rc = cli.main(["pair", "--phone", "iphone-13-pro", "--link", f"udp://127.0.0.1:{port}",
                       "--key-out", str(tmp_path / "k"), "--timeout", "2"])  # fmt: skip
        assert rc == 0
        before = pairing_store.record_path("00000000c0ffee01").read_bytes()
        rc = cli.main(["pair", "--verify", "00000000c0ffee01", "--timeout", "2"])
        assert rc == 1
        assert "holds a different pairing key" in capsys.readouterr().err
        assert pairing_store.record_path("00000000c0ffee01").read_bytes() == before
        assert mod.applied == []
    finally:
        mod.stop()


def test_unreachable_or_unknown_module_changes_nothing(tmp_path, capsys, config_home):
    port = free_udp_port()
    args = ["pair", "--phone", "iphone-13-pro", "--link", f"udp://127.0.0.1:{port}",
            "--key-out", str(tmp_path / "k"), "--timeout", "0.5"]  # fmt: skip
    assert cli.main(args) == 1
    assert "no module answered" in capsys.readouterr().err
    mod = UdpFakeModule(MID, port).start()
    try:
        assert cli.main([*args, "--module", "deadbeef"]) == 1
        err = capsys.readouterr().err
        assert "module 00000000deadbeef did not answer" in err and "c0ffee01" in err
    finally:
        mod.stop()
    assert not (tmp_path / "k").exists()
    assert not (config_home / "patterntrack" / "pairings").exists()


def test_bad_arguments(tmp_path, capsys):
    assert cli.main(["pair", "--phone", "nokia-3310", "--key-out", "k"]) == 1
    assert "unknown phone model 'nokia-3310'; choose one of" in capsys.readouterr().err
    assert cli.main(["pair", "--phone", "iphone-13-pro"]) == 2  # a usage error
    assert "--ssh USER@HOST" in capsys.readouterr().err
    assert cli.main(["pair", "--phone", "iphone-13-pro", "--key-out", "k", "--link", "tcp:x"]) == 1
    assert "use udp://HOST:PORT" in capsys.readouterr().err
    assert cli.main(["pair", "--phone", "iphone-13-pro", "--key-out", "k",
                     "--link", "serial:/dev/nonexistent-tty"]) == 1  # fmt: skip
    assert "cannot open /dev/nonexistent-tty" in capsys.readouterr().err
    assert cli.main(["unpair", "abc"]) == 1
    assert "no module '0000000000000abc' is paired" in capsys.readouterr().err
    assert cli.main(["pair", "--list-phones"]) == 0
    assert "iphone-13-pro" in capsys.readouterr().out


def test_pair_over_a_serial_pty_and_unpair(tmp_path, capsys):
    mod = PtyFakeModule(MID).start()
    try:
        key_file = tmp_path / "k"
        rc = cli.main(["pair", "--phone", "ipad-pro-11-2020", "--link", f"serial:{mod.device}",
                       "--key-out", str(key_file), "--timeout", "2"])  # fmt: skip
        assert rc == 0, capsys.readouterr().err
        mod.set_key(read_key(key_file))
        assert cli.main(["pair", "--verify", "c0ffee01", "--timeout", "2"]) == 0
        assert len(mod.applied) == 1
    finally:
        mod.stop()
    capsys.readouterr()
    assert cli.main(["unpair", "c0ffee01"]) == 0
    assert "forgot module 00000000c0ffee01" in capsys.readouterr().out
    assert pairing_store.list_records() == []


def test_several_modules_need_a_choice(tmp_path, capsys):
    port = free_udp_port()
    mods = [UdpFakeModule(MID + i, port).start() for i in range(2)]
    try:
        base = ["pair", "--phone", "iphone-13-pro", "--link", f"udp://127.0.0.1:{port}",
                "--timeout", "1"]  # fmt: skip
        assert cli.main([*base, "--key-out", str(tmp_path / "a")]) == 1
        assert "several modules answered" in capsys.readouterr().err
        assert cli.main([*base, "--key-out", str(tmp_path / "b"), "--module", "c0ffee02"]) == 0
        assert json.loads(pairing_store.record_path("00000000c0ffee02").read_text())["phone"]
    finally:
        for m in mods:
            m.stop()


def native_daemon():
    """patterntrackd built for this machine (release, check or another native build)."""
    import platform

    from patterntrack_cli.image_builder import elf_machine

    want = {"x86_64": 62, "aarch64": 183}.get(platform.machine())
    root = pairing_store.Path(__file__).resolve().parents[2] / "build"
    cands = [root / "release/firmware/patterntrackd", root / "check/firmware/patterntrackd"]
    cands += sorted(root.glob("*/firmware/patterntrackd"))
    for c in cands:
        if c.is_file() and os.access(c, os.X_OK) and elf_machine(c.read_bytes()[:64]) == want:
            return c
    return None


def test_pair_the_real_daemon_over_udp(tmp_path, capsys):
    import subprocess

    import numpy as np
    from patterntrack.camera import Camera
    from patterntrack.capture import CaptureWriter

    daemon = native_daemon()
    if daemon is None:
        pytest.skip("patterntrackd is not built")
    cap = CaptureWriter(tmp_path / "cap", Camera.module_ir())
    for i in range(3):
        cap.write(i, np.full((360, 640), 12, np.uint8))
    port = free_udp_port()
    key_file = tmp_path / "pairing.key"

    def start(with_key: bool):
        cfg = {"module_id": MID, "counter_file": str(tmp_path / "counter"),
               "file": {"fps": 30, "loop": True}, "status_period_ms": 200}  # fmt: skip
        if with_key:
            cfg["key_file"] = str(key_file)
        (tmp_path / "d.json").write_text(json.dumps(cfg))
        return subprocess.Popen(
            [str(daemon), "--source", f"file:{tmp_path / 'cap'}", "--link",
             f"udp://127.0.0.1:{port}", "--config", str(tmp_path / "d.json")],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip

    proc = start(with_key=False)
    try:
        rc = cli.main(["pair", "--phone", "iphone-14-pro-max", "--link",
                       f"udp://127.0.0.1:{port}", "--key-out", str(key_file)])  # fmt: skip
        out = capsys.readouterr()
        assert rc == 0, out.err
        assert "found 00000000c0ffee01, " in out.out and "not paired" in out.out
        # Unpaired daemon refuses the signed config: clear message, record unverified.
        assert cli.main(["pair", "--verify", "c0ffee01"]) == 1
        assert "no pairing key" in capsys.readouterr().err
    finally:
        proc.terminate()
        proc.wait(5)
    proc = start(with_key=True)  # the key installed as key_file, daemon restarted
    try:
        rc = cli.main(["pair", "--verify", "c0ffee01"])
        out = capsys.readouterr()
        assert rc == 0, out.err
        assert pairing_store.load("00000000c0ffee01")["verified"] is True
    finally:
        proc.terminate()
        proc.wait(5)


FAKE_SSH = r"""#!{python}
import json, os, shutil, sys
with open(os.environ["FAKE_SSH_LOG"], "a") as f:
    f.write(json.dumps([os.path.basename(sys.argv[0])] + sys.argv[1:]) + "\n")
if os.path.basename(sys.argv[0]) == "scp":
    shutil.copy(sys.argv[-2], os.environ["FAKE_KEY_COPY"])
elif os.environ.get("FAKE_SSH_FAIL"):
    sys.stderr.write("sudo: a password is required\n")
    sys.exit(1)
"""


def test_pair_over_ssh_installs_the_key_and_verifies(tmp_path, capsys, monkeypatch):
    import sys
    import threading
    import time

    bindir = tmp_path / "bin"
    bindir.mkdir()
    for name in ("ssh", "scp"):
        p = bindir / name
        p.write_text(FAKE_SSH.format(python=sys.executable))
        p.chmod(0o755)
    monkeypatch.setenv("PATH", f"{bindir}{os.pathsep}{os.environ['PATH']}")
    monkeypatch.setenv("FAKE_SSH_LOG", str(tmp_path / "calls.jsonl"))
    copy = tmp_path / "key-on-module"
    monkeypatch.setenv("FAKE_KEY_COPY", str(copy))
    port = free_udp_port()
    mod = UdpFakeModule(MID, port).start()

    def module_restarts_with_the_key():
        deadline = time.monotonic() + 10
        while not copy.exists() and time.monotonic() < deadline:
            time.sleep(0.02)
        if copy.exists():
            mod.set_key(read_key(copy))

    th = threading.Thread(target=module_restarts_with_the_key, daemon=True)
    th.start()
    try:
        rc = cli.main(["pair", "--phone", "iphone-13-pro", "--link", f"udp://127.0.0.1:{port}",
                       "--ssh", "pi@module.local", "--timeout", "2"])  # fmt: skip
        out = capsys.readouterr()
        assert rc == 0, out.err
    finally:
        mod.stop()
    assert "paired with iphone-13-pro" in out.out
    rec = pairing_store.load("00000000c0ffee01")
    assert rec["verified"] is True and bytes.fromhex(rec["key"]) == read_key(copy)
    calls = [json.loads(line) for line in (tmp_path / "calls.jsonl").read_text().splitlines()]
    remote = calls[1][-1]
    assert calls[0][0] == "scp" and calls[1][0] == "ssh"
    assert "sudo install -D -m 600 -o root -g root" in remote and "/etc/patterntrack/" in remote
    assert "sudo systemctl restart patterntrackd" in remote
    # ...and selects the keyed config of a flashed module's unit.
    assert "PATTERNTRACK_CONFIG=/etc/patterntrack/patterntrackd.json" in remote
    assert "/etc/patterntrack/paired.env" in remote
    # An app token for the AR app, not the module's key.
    assert rec["app_token"] and rec["app_token"] not in (rec["key"],)
    assert f"app token for your AR app: {rec['app_token']}" in out.out

    # A module where sudo needs a password: clear message, the pairing stays as it was.
    monkeypatch.setenv("FAKE_SSH_FAIL", "1")
    before = pairing_store.record_path("00000000c0ffee01").read_bytes()
    mod = UdpFakeModule(MID, port).start()
    try:
        rc = cli.main(["pair", "--phone", "iphone-13-pro", "--link", f"udp://127.0.0.1:{port}",
                       "--ssh", "pi@module.local", "--timeout", "2"])  # fmt: skip
    finally:
        mod.stop()
    assert rc == 1
    err = capsys.readouterr().err
    assert "a password is required" in err and "may use sudo" in err
    assert pairing_store.record_path("00000000c0ffee01").read_bytes() == before


def test_scan_lists_modules_or_says_none(capsys):
    port = free_udp_port()
    link = f"udp://127.0.0.1:{port}"
    assert cli.main(["pair", "--scan", "--link", link, "--timeout", "0.3"]) == 1
    assert "no module found on USB or on" in capsys.readouterr().err
    mod = UdpFakeModule(MID, port).start()
    try:
        assert cli.main(["pair", "--scan", "--link", link, "--timeout", "1"]) == 0
    finally:
        mod.stop()
    assert f"{link}: 00000000c0ffee01" in capsys.readouterr().out


def test_pairing_records_readable_by_others_are_refused(capsys):
    path = pairing_store.save({"module_id": "00000000c0ffee01", "key": "00" * 32})
    os.chmod(path, 0o644)
    assert cli.main(["pair", "--verify", "c0ffee01", "--timeout", "0.2"]) == 1
    err = capsys.readouterr().err
    assert "readable by other users" in err and "chmod 600" in err
    path.write_text("{not json")
    os.chmod(path, 0o600)
    assert cli.main(["pair", "--verify", "c0ffee01", "--timeout", "0.2"]) == 1
    assert "unreadable" in capsys.readouterr().err
