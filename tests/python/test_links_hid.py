"""HID link reader: hidapi enumeration without a device (clear error, waiting mode) and
reassembly of reports that the C++ fragmenter wrote, 64- and 1024-byte reports."""

from __future__ import annotations

import os
import subprocess

import numpy as np
import pytest
from patterntrack import wire
from patterntrack.links import HidLink, NoDeviceError
from patterntrack.links.hid import find_devices
from test_links import check_frame, module_tool

NO_SUCH_VID, NO_SUCH_PID = 0xFFFE, 0xFFFD


def test_enumeration_finds_no_module_and_says_so():
    assert find_devices(NO_SUCH_VID, NO_SUCH_PID) == []
    with pytest.raises(NoDeviceError, match="no HID device with vid 0xfffe pid 0xfffd"):
        HidLink(NO_SUCH_VID, NO_SUCH_PID)
    with pytest.raises(NoDeviceError, match="path"):
        HidLink(path=b"/dev/hidraw-not-there")
    with pytest.raises(ValueError, match="64 or 1024"):
        HidLink(NO_SUCH_VID, NO_SUCH_PID, report_size=100, wait=True)


def test_waiting_for_a_module_that_does_not_come():
    link = HidLink(NO_SUCH_VID, NO_SUCH_PID, wait=True, retry_interval=0.05)
    assert link.recv(0.2) is None
    assert link.stats["open_failures"] >= 2
    with pytest.raises(ConnectionError, match="not connected"):
        link.send(b"x", 1)


@pytest.mark.parametrize("report_size", [64, 1024])
def test_reports_from_the_cpp_fragmenter_reassemble(report_size):
    r, w = os.pipe()
    tool = subprocess.Popen(
        [
            module_tool(),
            "--link",
            f"fd:{w}",
            "--module-id",
            "0x71",
            "--frames",
            "5",
            "--dots",
            "144",
            "--period-ms",
            "1",
            "--hid-report",
            str(report_size),
        ],
        pass_fds=[w],
    )
    os.close(w)
    data = b""
    while chunk := os.read(r, 65536):
        data += chunk
    os.close(r)
    assert tool.wait(10) == 0
    assert len(data) % report_size == 0
    link = HidLink(NO_SUCH_VID, NO_SUCH_PID, report_size=report_size, paired={0x71}, wait=True)
    got = []
    reports = [data[i : i + report_size] for i in range(0, len(data), report_size)]
    del reports[3]  # one report of the first dot frame lost: only that frame is dropped
    for rep in reports:
        got += link.receive_report(rep)
    types = [wire.type_name(x.type) for x in got]
    if report_size == 64:
        assert types == ["device_info"] + ["dot_frame"] * 4
        assert [x.payload.sequence for x in got[1:]] == [1, 2, 3, 4]
    else:  # the device info is one report; the lost one was the 2nd frame's first half
        assert types == ["device_info", "dot_frame"] + ["dot_frame"] * 3
        assert [x.payload.sequence for x in got[1:]] == [0, 2, 3, 4]
    for x in got[1:]:
        check_frame(x.payload, 144)
    assert link.stats["fragment_errors"] >= 1


def test_unpaired_module_frames_are_dropped_after_reassembly():
    f = wire.make_dot_frame(0x99, 1, pixels=np.ones((10, 2)))
    link = HidLink(NO_SUCH_VID, NO_SUCH_PID, paired={0x71}, wait=True)
    assert link.report_size == 1024  # the module's gadget default (high speed)
    out = []
    for rep in wire.fragment_hid(wire.encode(0x99, f), link.report_size):
        out += link.receive_report(rep)
    assert out == [] and link.stats["unpaired_dropped"] == 1
