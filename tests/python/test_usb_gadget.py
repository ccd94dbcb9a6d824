"""firmware/system/usb-gadget.sh under dash (Raspberry Pi OS's /bin/sh) against a fake
configfs tree: the HID report descriptor bytes, the report length, the UDC it binds and
its bounded wait for a USB device controller that appears late. A fake configfs tree
(plain directories) and stub modprobe/mountpoint stand in for the kernel here."""

from __future__ import annotations

import os
import shutil
import subprocess
import threading
import time

import pytest
from test_firmware_support import ROOT

SCRIPT = ROOT / "firmware" / "system" / "usb-gadget.sh"
UNIT = ROOT / "firmware" / "system" / "patterntrack-gadget.service"

# HID 1.11 items: vendor page, usage, collection, logical 0..255, 8-bit fields,
# count R, input; count R, output; end collection.
HEAD = bytes.fromhex("06 00ff 09 01 a1 01 15 00 26 ff00 75 08")
COUNT = {64: bytes.fromhex("95 40"), 1024: bytes.fromhex("96 0004")}


def expected_descriptor(report_bytes: int) -> bytes:
    c = COUNT[report_bytes]
    return HEAD + c + bytes.fromhex("09 01 81 02") + c + bytes.fromhex("09 01 91 02 c0")


@pytest.fixture
def fake_system(tmp_path):
    dash = shutil.which("dash")
    if not dash:
        pytest.skip("dash not installed (apt install dash)")
    stubs = tmp_path / "bin"
    stubs.mkdir()
    for tool in ("modprobe", "mountpoint"):
        (stubs / tool).write_text("#!/bin/sh\nexit 0\n")
        (stubs / tool).chmod(0o755)
    configfs = tmp_path / "configfs"
    configfs.mkdir()
    udc = tmp_path / "udc"
    udc.mkdir()
    env = {
        **os.environ,
        "PATH": f"{stubs}:{os.environ['PATH']}",
        "PT_CONFIGFS": str(configfs),
        "PT_UDC_CLASS": str(udc),
    }
    return dash, env, configfs / "usb_gadget" / "patterntrack", udc


def run(dash, env, *args, wait_s=30):
    return subprocess.run(
        [dash, str(SCRIPT), *args],
        env={**env, "PT_UDC_WAIT_S": str(wait_s)},
        capture_output=True,
        timeout=60,
        check=False,
    )


@pytest.mark.parametrize("report_bytes", [64, 1024])
def test_descriptor_bytes_under_dash(fake_system, report_bytes):
    dash, env, gadget, udc = fake_system
    (udc / "3f980000.usb").touch()
    r = run(dash, env, "up", str(report_bytes))
    assert r.returncode == 0, r.stderr.decode()
    desc = (gadget / "functions" / "hid.usb0" / "report_desc").read_bytes()
    assert desc == expected_descriptor(report_bytes)
    assert len(desc) == {64: 27, 1024: 29}[report_bytes]
    assert (gadget / "functions" / "hid.usb0" / "report_length").read_text() == f"{report_bytes}\n"
    assert (gadget / "UDC").read_text() == "3f980000.usb\n"
    assert (gadget / "idVendor").read_text() == "0x1d6b\n"
    assert os.path.islink(gadget / "configs" / "c.1" / "hid.usb0")


def test_default_is_1024_byte_reports(fake_system):
    dash, env, gadget, udc = fake_system
    (udc / "fe980000.usb").touch()
    r = run(dash, env, "up")
    assert r.returncode == 0, r.stderr.decode()
    assert (gadget / "functions" / "hid.usb0" / "report_desc").read_bytes() == (
        expected_descriptor(1024)
    )


def test_bad_report_size_is_refused(fake_system):
    dash, env, gadget, udc = fake_system
    (udc / "fe980000.usb").touch()
    r = run(dash, env, "up", "512")
    assert r.returncode == 2
    assert b"64 or 1024" in r.stderr
    assert not gadget.exists()


def test_waits_for_a_late_udc(fake_system):
    dash, env, gadget, udc = fake_system
    appear_after_s = 1.5
    timer = threading.Timer(appear_after_s, (udc / "3f980000.usb").touch)
    t0 = time.monotonic()
    timer.start()
    try:
        r = run(dash, env, "up", wait_s=10)
    finally:
        timer.cancel()
    elapsed = time.monotonic() - t0
    assert r.returncode == 0, r.stderr.decode()
    assert elapsed >= appear_after_s
    assert (gadget / "UDC").read_text() == "3f980000.usb\n"


def test_gives_up_after_the_wait_with_a_message(fake_system):
    dash, env, gadget, udc = fake_system
    t0 = time.monotonic()
    r = run(dash, env, "up", wait_s=2)
    elapsed = time.monotonic() - t0
    assert r.returncode == 1
    assert b"no USB device controller" in r.stderr and b"dwc2" in r.stderr
    assert 2 <= elapsed < 10
    assert not (gadget / "UDC").exists()


def test_unit_retries_and_orders_before_the_daemon():
    unit = UNIT.read_text()
    lines = {ln.split("=", 1)[0]: ln.split("=", 1)[1] for ln in unit.splitlines() if "=" in ln}
    assert lines["Restart"] == "on-failure"
    assert int(lines["StartLimitBurst"]) >= 2
    assert "patterntrackd.service" in lines["Before"]
    assert "sys-kernel-config.mount" in lines["After"]
    assert lines["ExecStart"].endswith("usb-gadget.sh up 1024")
    # The wait in the script must fit the unit's start timeout.
    assert int(lines["TimeoutStartSec"]) > 30
