"""`patterntrack flash` on a real disk image (MBR and GPT, FAT boot + ext4 root, built
with sfdisk, mkfs.vfat and mkfs.ext4 -d) read back with mtools and debugfs, and the
ssh path against a recording fake `ssh`/`scp` on PATH."""

from __future__ import annotations

import json
import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from patterntrack.camera import Camera
from patterntrack_cli import cli
from patterntrack_cli.image_builder import (
    BLOCK_BEGIN,
    DiskImage,
    build_plan,
    edit_cmdline_txt,
    edit_config_txt,
)

REPO = Path(__file__).resolve().parents[2]
SYSTEM = REPO / "firmware" / "system"
TOOLS = ["sfdisk", "mkfs.vfat", "mkfs.ext4", "mcopy", "mtype", "debugfs"]
pytestmark = pytest.mark.skipif(
    any(shutil.which(t) is None for t in TOOLS), reason="mtools/e2fsprogs/dosfstools/fdisk missing"
)
CMDLINE = "console=serial0,115200 console=tty1 root=PARTUUID=1234-02 rootfstype=ext4 rootwait\n"
CONFIG = "# Raspberry Pi config\ndtparam=audio=on\ncamera_auto_detect=1\n[cm4]\notg_mode=1\n"


CAMERA_LIBS = ("libcamera.so.0.7", "libcamera-base.so.0.7", "libc.so.6")


def fake_daemon(path: Path, needed: tuple[str, ...] | None = CAMERA_LIBS) -> Path:
    """An aarch64 ELF64 with the headers the flash checks read: machine 183 and, unless
    `needed` is None (a static program), a dynamic loader and DT_NEEDED libraries."""
    import struct

    hdr = bytearray(64)
    hdr[:4] = b"\x7fELF"
    hdr[4], hdr[5], hdr[6] = 2, 1, 1
    struct.pack_into("<HH", hdr, 16, 2 if needed is None else 3, 183)
    if needed is None:
        path.write_bytes(bytes(hdr) + b"patterntrackd body" * 100)
        return path
    interp = b"/lib/ld-linux-aarch64.so.1\0"
    strtab, offsets = b"\0", []
    for name in needed:
        offsets.append(len(strtab))
        strtab += name.encode() + b"\0"
    ph_off, n_ph = 64, 3
    interp_off = ph_off + 56 * n_ph
    str_off = interp_off + len(interp)
    dyn_off = (str_off + len(strtab) + 7) // 8 * 8
    dyn = b"".join(struct.pack("<qQ", 1, o) for o in offsets)
    dyn += struct.pack("<qQ", 5, str_off) + struct.pack("<qQ", 0, 0)
    body = b"patterntrackd body" * 100
    total = dyn_off + len(dyn) + len(body)
    struct.pack_into("<Q", hdr, 32, ph_off)
    struct.pack_into("<HHH", hdr, 52, 64, 56, n_ph)
    phdrs = struct.pack("<IIQQQQQQ", 1, 5, 0, 0, 0, total, total, 0x1000)  # PT_LOAD, vaddr = offset
    phdrs += struct.pack("<IIQQQQQQ", 3, 4, interp_off, interp_off, 0, len(interp), len(interp), 1)
    phdrs += struct.pack("<IIQQQQQQ", 2, 6, dyn_off, dyn_off, 0, len(dyn), len(dyn), 8)
    data = bytes(hdr) + phdrs + interp + strtab
    data += b"\0" * (dyn_off - len(data)) + dyn + body
    path.write_bytes(data)
    return path


def make_image(tmp: Path, label: str = "dos") -> Path:
    img = tmp / "pi.img"
    with open(img, "wb") as f:
        f.truncate(72 * 1024 * 1024)
    if label == "dos":
        table = "label: dos\nstart=2048, size=32768, type=c\nstart=34816, type=83\n"
    else:
        table = (
            "label: gpt\nstart=2048, size=32768, type=EBD0A0A2-B9E5-4433-87C0-68B6B72699C7\n"
            "start=34816, size=100000, type=0FC63DAF-8483-4772-8E79-3D69D8477DE4\n"
        )
    subprocess.run(["sfdisk", "-q", str(img)], input=table.encode(), check=True)
    boot = tmp / "boot.fat"
    subprocess.run(["mkfs.vfat", "-C", str(boot), "16384"], check=True, capture_output=True)
    for name, text in (("cmdline.txt", CMDLINE), ("config.txt", CONFIG)):
        (tmp / name).write_text(text)
        subprocess.run(["mcopy", "-i", str(boot), str(tmp / name), f"::/{name}"], check=True)
    rootdir = tmp / "rootfs"
    (rootdir / "etc" / "systemd" / "system").mkdir(parents=True)
    (rootdir / "usr" / "bin").mkdir(parents=True)
    (rootdir / "etc" / "hostname").write_text("raspberrypi\n")
    (rootdir / "etc" / "hosts").write_text("127.0.0.1\tlocalhost\n::1\t\tlocalhost\n"
                                           "127.0.1.1\t\traspberrypi\n")  # fmt: skip
    rfkill = rootdir / "var" / "lib" / "systemd" / "rfkill"
    rfkill.mkdir(parents=True)
    (rfkill / "platform-3f300000.mmcnr:wlan").write_text("1\n")  # Wi-Fi blocked until set up
    (rfkill / "platform-soc:bluetooth").write_text("0\n")
    root = tmp / "root.ext4"
    subprocess.run(["mkfs.ext4", "-q", "-F", "-d", str(rootdir), str(root), "40M"], check=True)
    with open(img, "r+b") as f:
        f.seek(2048 * 512)
        f.write(boot.read_bytes())
        f.seek(34816 * 512)
        f.write(root.read_bytes())
    return img


def write_units(folder: Path) -> Path:
    """Unit files in the firmware's style, for the plan-building tests."""
    folder.mkdir()
    (folder / "patterntrack-gadget.sh").write_text("#!/bin/sh\necho gadget\n")
    (folder / "patterntrack-gadget.service").write_text(
        "[Unit]\nDescription=gadget\n[Service]\nType=oneshot\n"
        "ExecStart=/usr/local/sbin/patterntrack-gadget.sh\n[Install]\nWantedBy=sysinit.target\n"
    )
    (folder / "patterntrackd.service").write_text(
        "[Unit]\nDescription=d\n[Service]\nExecStart=/usr/local/bin/patterntrackd --source "
        "libcamera --link hid:/dev/hidg0 --config /etc/patterntrack/patterntrackd.json\n"
        "[Install]\nWantedBy=multi-user.target\n"
    )
    return folder


def debugfs(img: Path, part_offset: int, cmd: str) -> str:
    p = subprocess.run(
        ["debugfs", "-R", cmd, f"{img}?offset={part_offset}"], capture_output=True, text=True
    )
    return p.stdout


def test_config_and_cmdline_edits_are_idempotent():
    once = edit_config_txt(CONFIG, ["[all]", "dtoverlay=ov5647"])
    assert once.startswith(CONFIG.rstrip("\n"))
    assert edit_config_txt(once, ["[all]", "dtoverlay=ov5647"]) == once
    assert once.count(BLOCK_BEGIN) == 1
    c1 = edit_cmdline_txt(CMDLINE, ("dwc2", "libcomposite"))
    assert "rootwait modules-load=dwc2,libcomposite" in c1 and c1.count("\n") == 1
    assert edit_cmdline_txt(c1, ("dwc2", "libcomposite")) == c1
    merged = edit_cmdline_txt("root=/dev/x modules-load=i2c-dev", ("dwc2",))
    assert "modules-load=i2c-dev,dwc2" in merged


@pytest.mark.parametrize("label", ["dos", "gpt"])
def test_offline_flash_writes_a_bootable_module_image(tmp_path, capsys, label):
    img = make_image(tmp_path, label)
    daemon = fake_daemon(tmp_path / "patterntrackd")
    units = write_units(tmp_path / "system")
    cfg = tmp_path / "patterntrackd.json"
    cfg.write_text('{"key_file": "/etc/patterntrack/pairing.key", '
                   '"camera": {"camera_file": "/etc/patterntrack/camera.json"}}\n')  # fmt: skip
    key = tmp_path / "pairing.key"
    key.write_text("ab" * 32 + "\n")
    cam = tmp_path / "camera.json"
    cam.write_text(json.dumps(Camera.module_ir().to_dict()) + "\n")
    args = ["flash", str(img), "--daemon", str(daemon), "--system-dir", str(units),
            "--config", str(cfg), "--enable-ssh",
            "--key", str(key), "--camera", str(cam)]  # fmt: skip
    assert cli.main(args) == 0, capsys.readouterr().err
    out = capsys.readouterr().out
    assert "verified" in out
    # Read everything back with the same tools a user would use.
    d = DiskImage(img)
    assert d.read_root("/usr/local/bin/patterntrackd") == daemon.read_bytes()
    assert d.read_root("/etc/patterntrack/patterntrackd.json") == cfg.read_bytes()
    assert d.read_root("/etc/patterntrack/pairing.key") == key.read_bytes()
    assert d.read_root("/etc/patterntrack/camera.json") == cam.read_bytes()
    assert "Mode:  0600" in debugfs(img, d.root.start, "stat /etc/patterntrack/pairing.key")
    assert d.read_root("/usr/local/sbin/patterntrack-gadget.sh").startswith(b"#!/bin/sh")
    st = debugfs(img, d.root.start, "stat /usr/local/bin/patterntrackd")
    assert "Mode:  0755" in st and "User:     0" in st
    link = debugfs(img, d.root.start, "stat /etc/systemd/system/multi-user.target.wants/"
                   "patterntrackd.service")  # fmt: skip
    assert "Type: symlink" in link and "/etc/systemd/system/patterntrackd.service" in link
    assert "Type: symlink" in debugfs(
        img, d.root.start, "stat /etc/systemd/system/sysinit.target.wants/"
        "patterntrack-gadget.service"
    )  # fmt: skip
    assert d.read_root("/etc/hostname") == b"raspberrypi\n"  # existing files untouched
    config = d.read_boot("config.txt").decode()
    assert "dtoverlay=ov5647" in config and "dtoverlay=dwc2,dr_mode=peripheral" in config
    assert config.startswith("# Raspberry Pi config")
    assert "modules-load=dwc2,libcomposite" in d.read_boot("cmdline.txt").decode()
    assert d.read_boot("ssh") == b""
    fsck = subprocess.run(["e2fsck", "-fn", f"{img}?offset={d.root.start}"], capture_output=True)
    assert fsck.returncode == 0, fsck.stdout.decode()
    # Flashing again replaces the files and leaves one managed block.
    assert cli.main(args) == 0
    assert d.read_boot("config.txt").decode().count(BLOCK_BEGIN) == 1


@pytest.mark.skipif(not list(SYSTEM.glob("*.service")), reason="firmware/system not present yet")
def test_offline_flash_with_the_firmware_system_files(tmp_path, capsys):
    img = make_image(tmp_path)
    daemon = fake_daemon(tmp_path / "patterntrackd")
    assert cli.main(["flash", str(img), "--daemon", str(daemon)]) == 0, capsys.readouterr().err
    d = DiskImage(img)
    for unit in SYSTEM.glob("*.service"):
        assert d.read_root(f"/etc/systemd/system/{unit.name}") == unit.read_bytes()
    plan = build_plan(daemon, SYSTEM)
    for f in plan.files:  # the daemon, scripts, units and the firmware's default config
        assert d.read_root(f.dest) == f.data


def test_offline_flash_refuses_wrong_inputs(tmp_path, capsys):
    img = make_image(tmp_path)
    units = write_units(tmp_path / "system")
    native = tmp_path / "native"
    native.write_bytes(Path(sys.executable).resolve().read_bytes()[:4096])
    assert cli.main(["flash", str(img), "--daemon", str(native), "--system-dir", str(units)]) == 1
    assert "not aarch64" in capsys.readouterr().err
    daemon = fake_daemon(tmp_path / "patterntrackd")
    before = img.read_bytes()
    junk = tmp_path / "junk.img"
    junk.write_bytes(b"\0" * 1024 * 1024)
    assert cli.main(["flash", str(junk), "--daemon", str(daemon), "--system-dir", str(units)]) == 1
    err = capsys.readouterr().err
    assert "partition" in err
    assert cli.main(["flash", str(tmp_path / "none.img"), "--daemon", str(daemon),
                     "--system-dir", str(units)]) == 1  # fmt: skip
    assert "no such image" in capsys.readouterr().err
    assert cli.main(["flash", str(img), "--daemon", str(daemon),
                     "--system-dir", str(tmp_path)]) == 1  # fmt: skip
    assert "no systemd units" in capsys.readouterr().err
    assert img.read_bytes() == before
    assert cli.main(["flash"]) == 2  # a usage error
    assert "give an image file" in capsys.readouterr().err


FAKE_SSH = r"""#!{python}
import json, os, sys
log = os.environ["FAKE_SSH_LOG"]
with open(log, "a") as f:
    f.write(json.dumps([os.path.basename(sys.argv[0])] + sys.argv[1:]) + "\n")
if os.path.basename(sys.argv[0]) == "ssh":
    remote = sys.argv[-1]
    if os.environ.get("FAKE_SSH_FAIL"):
        sys.stderr.write("ssh: connect to host pi port 22: Connection refused\n")
        sys.exit(255)
    if remote.startswith("mktemp"):
        print("/tmp/patterntrack-flash.abc123")
    elif remote.startswith("if [ -d /boot/firmware ]"):
        print("/boot/firmware")
    elif remote.startswith("cat") and remote.endswith("config.txt"):
        sys.stdout.write({config!r})
    elif remote.startswith("cat") and remote.endswith("cmdline.txt"):
        sys.stdout.write({cmdline!r})
else:
    # scp: keep a copy of what would be sent
    src, dst = sys.argv[-2], sys.argv[-1]
    os.makedirs(os.environ["FAKE_SCP_DIR"], exist_ok=True)
    keep = os.path.join(os.environ["FAKE_SCP_DIR"], os.path.basename(dst))
    with open(src, "rb") as a, open(keep, "wb") as b:
        b.write(a.read())
"""


@pytest.fixture
def fake_ssh(tmp_path, monkeypatch):
    bindir = tmp_path / "bin"
    bindir.mkdir()
    text = FAKE_SSH.format(python=sys.executable, config=CONFIG, cmdline=CMDLINE)
    for name in ("ssh", "scp"):
        p = bindir / name
        p.write_text(text)
        p.chmod(p.stat().st_mode | stat.S_IXUSR)
    monkeypatch.setenv("PATH", f"{bindir}{os.pathsep}{os.environ['PATH']}")
    monkeypatch.setenv("FAKE_SSH_LOG", str(tmp_path / "calls.jsonl"))
    monkeypatch.setenv("FAKE_SCP_DIR", str(tmp_path / "sent"))
    return tmp_path


def _calls(root: Path) -> list[list[str]]:
    import json

    return [json.loads(line) for line in (root / "calls.jsonl").read_text().splitlines()]


def test_ssh_flash_copies_installs_and_enables(fake_ssh, capsys):
    daemon = fake_daemon(fake_ssh / "patterntrackd")
    units = write_units(fake_ssh / "system")
    args = ["flash", "--ssh", "pi@module.local", "--daemon", str(daemon),
            "--system-dir", str(units), "--reboot"]  # fmt: skip
    assert cli.main(args) == 0, capsys.readouterr().err
    calls = _calls(fake_ssh)
    scps = [c for c in calls if c[0] == "scp"]
    assert all(c[-1].startswith("pi@module.local:/tmp/patterntrack-flash.abc123/") for c in scps)
    sent = fake_ssh / "sent"
    assert (sent / "00-patterntrackd").read_bytes() == daemon.read_bytes()
    assert "dtoverlay=dwc2,dr_mode=peripheral" in (sent / "config.txt").read_text()
    assert "modules-load=dwc2,libcomposite" in (sent / "cmdline.txt").read_text()
    install = [c for c in calls if c[0] == "ssh" and "sudo install" in c[-1]]
    assert len(install) == 1
    script = install[0][-1]
    assert "/usr/local/bin/patterntrackd" in script and "-m 755" in script
    assert (
        "sudo install -m 644 /tmp/patterntrack-flash.abc123/config.txt "
        "/boot/firmware/config.txt" in script
    )
    assert "sudo systemctl daemon-reload" in script
    assert "sudo systemctl enable patterntrack-gadget.service patterntrackd.service" in script
    assert all("BatchMode=yes" in c for c in calls)
    assert calls[-1][-1] == "sudo systemctl reboot"


def test_ssh_flash_unreachable_module(fake_ssh, capsys, monkeypatch):
    monkeypatch.setenv("FAKE_SSH_FAIL", "1")
    daemon = fake_daemon(fake_ssh / "patterntrackd")
    units = write_units(fake_ssh / "system")
    rc = cli.main(["flash", "--ssh", "pi@nowhere", "--daemon", str(daemon),
                   "--system-dir", str(units)])  # fmt: skip
    err = capsys.readouterr().err
    assert rc == 1
    assert "Connection refused" in err and "logs in without a password" in err
    assert cli.main(["flash", "--ssh", "bad target;rm", "--daemon", str(daemon),
                     "--system-dir", str(units)]) == 1  # fmt: skip
    assert "USER@HOST" in capsys.readouterr().err


def _cfg_with_mode(tmp: Path) -> Path:
    cfg = tmp / "patterntrackd.json"
    cfg.write_text(json.dumps({
        "key_file": "/etc/patterntrack/pairing.key",
        "camera": {"camera_file": "/etc/patterntrack/camera.json", "width": 640, "height": 360},
    }))  # fmt: skip
    return cfg


def test_flash_refuses_a_daemon_without_camera_support_unless_asked(tmp_path, capsys):
    img = make_image(tmp_path)
    units = write_units(tmp_path / "system")
    static = fake_daemon(tmp_path / "static", needed=None)
    nolib = fake_daemon(tmp_path / "nolib", needed=("libc.so.6",))
    base = ["flash", str(img), "--system-dir", str(units), "--dry-run"]
    assert cli.main([*base, "--daemon", str(static)]) == 1
    err = capsys.readouterr().err
    assert "static program" in err and "no camera support" in err and "--allow-sim-daemon" in err
    assert cli.main([*base, "--daemon", str(nolib)]) == 1
    assert "linked without libcamera" in capsys.readouterr().err
    # Asked for: it still cannot run the camera source.
    assert cli.main([*base, "--daemon", str(static), "--allow-sim-daemon"]) == 1
    assert "--source sim:DIR" in capsys.readouterr().err
    assert cli.main([*base, "--daemon", str(static), "--allow-sim-daemon",
                     "--source", "sim:/var/lib/patterntrack/sim"]) == 0  # fmt: skip
    assert "patterntrackd needs: none (static)" in capsys.readouterr().out
    cam = fake_daemon(tmp_path / "cam")
    assert cli.main([*base, "--daemon", str(cam)]) == 0
    assert "patterntrackd needs: libcamera.so.0.7" in capsys.readouterr().out


def test_flash_fits_the_camera_model_to_the_daemons_mode(tmp_path, capsys):
    img = make_image(tmp_path)
    units = write_units(tmp_path / "system")
    daemon = fake_daemon(tmp_path / "patterntrackd")
    cfg = _cfg_with_mode(tmp_path)
    photos = Camera.module_ir((0.1, -0.05, 0.001, 0.0, 0.01)).scaled(1440, 810)
    cam = tmp_path / "camera.json"
    cam.write_text(json.dumps(photos.to_dict()))
    args = ["flash", str(img), "--daemon", str(daemon), "--system-dir", str(units),
            "--config", str(cfg), "--camera", str(cam)]  # fmt: skip
    assert cli.main(args) == 0, capsys.readouterr().err
    assert "is 1440x810; the daemon streams 640x360: rescaled" in capsys.readouterr().out
    got = Camera.from_dict(json.loads(DiskImage(img).read_root("/etc/patterntrack/camera.json")))
    want = Camera.module_ir((0.1, -0.05, 0.001, 0.0, 0.01))
    assert (got.width, got.height) == (640, 360) and got.dist == want.dist
    assert np.allclose([got.fx, got.fy, got.cx, got.cy], [want.fx, want.fy, want.cx, want.cy])
    # Another aspect ratio (another sensor crop): refused, nothing written.
    cam.write_text(json.dumps(Camera.module_ir().scaled(1456, 1088).to_dict()))
    before = img.read_bytes()
    assert cli.main(args) == 1
    assert "another aspect ratio" in capsys.readouterr().err
    assert img.read_bytes() == before


def test_flash_sets_up_link_user_wifi_hostname_and_an_unpaired_start(tmp_path, capsys):
    img = make_image(tmp_path)
    units = write_units(tmp_path / "system")
    daemon = fake_daemon(tmp_path / "patterntrackd")
    cfg = _cfg_with_mode(tmp_path)
    (tmp_path / "pw").write_text("correct horse\n")
    (tmp_path / "psk").write_text("wifi passphrase\n")
    (tmp_path / "id.pub").write_text("ssh-ed25519 AAAATEST me@host\n")
    args = ["flash", str(img), "--daemon", str(daemon), "--system-dir", str(units),
            "--config", str(cfg), "--link", "udp://myhost.local:9750", "--hostname",
            "patterntrack", "--user", "pi", "--password-file", str(tmp_path / "pw"),
            "--ssh-key", str(tmp_path / "id.pub"), "--wifi-country", "GB", "--wifi-ssid",
            "Home Net", "--wifi-psk-file", str(tmp_path / "psk")]  # fmt: skip
    assert cli.main(args) == 0, capsys.readouterr().err
    out = capsys.readouterr().out
    assert "missing: no --key" in out and "missing: no --camera" in out
    d = DiskImage(img)
    drop = d.read_root("/etc/systemd/system/patterntrackd.service.d/flash.conf").decode()
    assert "ExecStart=\n" in drop
    assert ("ExecStart=/usr/local/bin/patterntrackd --source libcamera --link "
            "udp://myhost.local:9750 --config ${PATTERNTRACK_CONFIG}") in drop  # fmt: skip
    assert "Environment=PATTERNTRACK_CONFIG=/etc/patterntrack/patterntrackd-unpaired.json" in drop
    assert "EnvironmentFile=-/etc/patterntrack/paired.env" in drop
    unpaired = json.loads(d.read_root("/etc/patterntrack/patterntrackd-unpaired.json"))
    assert unpaired["key_file"] == "" and unpaired["camera"]["width"] == 640
    assert not d.exists("/etc/patterntrack/paired.env")  # no key yet
    user = d.read_boot("userconf.txt").decode()
    assert user.startswith("pi:$6$") and "correct horse" not in user
    assert d.read_boot("ssh") == b""  # a login key enables ssh
    assert d.read_root("/etc/ssh/authorized_keys.d/pi") == b"ssh-ed25519 AAAATEST me@host\n"
    assert b"/etc/ssh/authorized_keys.d/%u" in d.read_root(
        "/etc/ssh/sshd_config.d/patterntrack.conf"
    )
    nm = d.read_root(
        "/etc/NetworkManager/system-connections/patterntrack-wifi.nmconnection"
    ).decode()
    assert "ssid=Home Net" in nm and "psk=wifi passphrase" in nm and "key-mgmt=wpa-psk" in nm
    nm_stat = "stat /etc/NetworkManager/system-connections/patterntrack-wifi.nmconnection"
    assert "Mode:  0600" in debugfs(img, d.root.start, nm_stat)
    assert "cfg80211.ieee80211_regdom=GB" in d.read_boot("cmdline.txt").decode()
    assert d.read_root("/var/lib/systemd/rfkill/platform-3f300000.mmcnr:wlan") == b"0\n"
    assert d.read_root("/var/lib/systemd/rfkill/platform-soc:bluetooth") == b"0\n"
    assert d.read_root("/etc/hostname") == b"patterntrack\n"
    hosts = d.read_root("/etc/hosts").decode()
    assert "127.0.1.1\tpatterntrack" in hosts and "raspberrypi" not in hosts
    assert "::1" in hosts
    # With a key: the key and paired.env, which selects the keyed config.
    key = tmp_path / "pairing.key"
    key.write_text("ab" * 32 + "\n")
    assert cli.main([*args, "--key", str(key)]) == 0
    assert d.read_root("/etc/patterntrack/paired.env") == (
        b"PATTERNTRACK_CONFIG=/etc/patterntrack/patterntrackd.json\n"
    )
    fsck = subprocess.run(["e2fsck", "-fn", f"{img}?offset={d.root.start}"], capture_output=True)
    assert fsck.returncode == 0, fsck.stdout.decode()


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--link", "tcp://x:1"], "--link 'tcp://x:1'"),
        (["--hostname", "Bad_Name"], "--hostname"),
        (["--wifi-ssid", "x"], "Wi-Fi needs all of"),
        (["--wifi-country", "gb", "--wifi-ssid", "x", "--wifi-psk-file", "PSK"], "ISO 3166"),
        (["--user", "pi"], "needs a way to log in"),
        (["--ssh-key", "KEY"], "need --user"),
    ],
)
def test_flash_refuses_bad_setup_options(tmp_path, capsys, extra, message):
    img = make_image(tmp_path)
    (tmp_path / "psk").write_text("long enough\n")
    (tmp_path / "k.pub").write_text("ssh-ed25519 AAAA x\n")
    extra = [
        {"PSK": str(tmp_path / "psk"), "KEY": str(tmp_path / "k.pub")}.get(a, a) for a in extra
    ]
    args = ["flash", str(img), "--daemon", str(fake_daemon(tmp_path / "d")),
            "--system-dir", str(write_units(tmp_path / "system")), *extra]  # fmt: skip
    assert cli.main(args) == 1
    assert message in capsys.readouterr().err


def test_ssh_flash_refuses_first_boot_options(fake_ssh, capsys):
    rc = cli.main(["flash", "--ssh", "pi@module.local", "--hostname", "x",
                   "--daemon", str(fake_daemon(fake_ssh / "d"))])  # fmt: skip
    assert rc == 2 and "only for an image" in capsys.readouterr().err
