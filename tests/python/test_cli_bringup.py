"""From a box of parts to peer poses, as far as this machine allows: the README's
flash, pair and track commands (read from the README itself), on a test image.

After `flash`, the image's root file system is read back (debugfs rdump) and its
enabled systemd units are "booted": their ExecStartPre/ExecStart commands, with the
drop-ins, Environment= and EnvironmentFile= flash wrote, run in the units' After=
order under qemu-aarch64 with the image's root as the file-system prefix (`-L`), and
/var/lib/patterntrack (StateDirectory=) bound from the image in a private mount
namespace where `unshare` allows it. What stands in:
  - the static simulator daemon (no libcamera: the camera daemon needs the Pi's
    libraries and camera), installed with --allow-sim-daemon and a capture folder as
    its camera (`--source sim:...`, the folder placed in the image's root here);
  - the USB gadget script is not run (it needs configfs and the Pi's USB controller);
  - `ssh`/`scp` are fakes that apply the remote commands to the image's files (and
    turn `systemctl restart` into a restart of the booted daemon);
  - the README's host name (myhost.local:9750) becomes 127.0.0.1 and a free port.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import patterntrack as pt
import pytest
from patterntrack.camera import Camera
from patterntrack_cli import cli, pairing_store
from patterntrack_cli.elf_info import EM_AARCH64, ElfError, read_elf
from test_cli_flash import TOOLS, make_image

REPO = Path(__file__).resolve().parents[2]
QEMU = shutil.which("qemu-aarch64")


def sim_daemon() -> Path | None:
    """A static aarch64 patterntrackd (the simulator build) under build/."""
    for c in sorted((REPO / "build").glob("*/firmware/patterntrackd")):
        try:
            info = read_elf(c.read_bytes())
        except (OSError, ElfError):
            continue
        if info.machine == EM_AARCH64 and info.interpreter is None:
            return c
    return None


pytestmark = [
    pytest.mark.skipif(any(shutil.which(t) is None for t in TOOLS), reason="image tools missing"),
    pytest.mark.skipif(QEMU is None, reason="qemu-aarch64 not installed (qemu-user)"),
    pytest.mark.skipif(not hasattr(pt, "Tracker"), reason="SDK Tracker not built"),
]


def readme_commands() -> dict[str, list[str]]:
    """The `patterntrack ...` commands of the README's "From a box of parts" section."""
    text = (REPO / "README.md").read_text()
    section = text.split("## From a box of parts to peer poses", 1)[1].split("\n## ", 1)[0]
    out: dict[str, list[str]] = {}
    for cmd in re.findall(r"`(patterntrack [^`]+)`", section):
        words = shlex.split(cmd)[1:]
        out.setdefault(words[0], words)
    return out


def substitute(words: list[str], subs: dict[str, str]) -> list[str]:
    for k in subs:
        assert k in words, f"the README's command no longer has {k!r}: {words}"
    return [subs.get(w, w) for w in words]


# ----------------------------------------------------------------------------- boot


def _unit_sections(text: str) -> list[tuple[str, str]]:
    out = []
    for line in text.splitlines():
        line = line.strip()
        if line and not line.startswith(("#", ";", "[")) and "=" in line:
            k, v = line.split("=", 1)
            out.append((k.strip(), v.strip()))
    return out


class Boot:
    """The enabled units of an image's root, started the way systemd would."""

    def __init__(self, root: Path):
        self.root = root
        self.log: list[str] = []
        self.procs: dict[str, subprocess.Popen] = {}
        self.units = self._enabled()
        ns = subprocess.run(["unshare", "-U", "-r", "-m", "true"], capture_output=True)
        self.private_mounts = ns.returncode == 0

    def _enabled(self) -> dict[str, list[tuple[str, str]]]:
        sysd = self.root / "etc/systemd/system"
        names = sorted({p.name for d in sysd.glob("*.wants") for p in d.iterdir()})
        units = {}
        for n in names:
            entries = _unit_sections((sysd / n).read_text())
            for drop in sorted((sysd / f"{n}.d").glob("*.conf")):
                entries += _unit_sections(drop.read_text())
            units[n] = entries
        return units

    def order(self) -> list[str]:
        done: list[str] = []

        def visit(n: str) -> None:
            if n in done:
                return
            for k, v in self.units[n]:
                if k == "After":
                    for dep in v.split():
                        if dep in self.units:
                            visit(dep)
            done.append(n)

        for n in self.units:
            visit(n)
        return done

    def commands(self, unit: str) -> list[list[str]]:
        """ExecStartPre..., ExecStart (an empty assignment resets), variables expanded."""
        env: dict[str, str] = {}
        pre: list[str] = []
        start: list[str] = []
        for k, v in self.units[unit]:
            if k == "Environment":
                for item in shlex.split(v):
                    a, b = item.split("=", 1)
                    env[a] = b
            elif k == "EnvironmentFile":
                path = self.root / v.lstrip("-").lstrip("/")
                if path.is_file():
                    for line in path.read_text().splitlines():
                        if "=" in line and not line.startswith("#"):
                            a, b = line.split("=", 1)
                            env[a.strip()] = b.strip()
                elif not v.startswith("-"):
                    raise AssertionError(f"{unit}: EnvironmentFile {v} is missing")
            elif k in ("ExecStartPre", "ExecStart"):
                lst = pre if k == "ExecStartPre" else start
                if v == "":
                    lst.clear()
                else:
                    lst.append(v)
        expand = lambda s: re.sub(r"\$\{(\w+)\}", lambda m: env.get(m.group(1), ""), s)  # noqa: E731
        return [shlex.split(expand(c)) for c in pre + start]

    def _argv(self, argv: list[str]) -> list[str] | None:
        prog = self.root / argv[0].lstrip("-@:+!").lstrip("/")
        with open(prog, "rb") as f:
            head = f.read(4)
        if head != b"\x7fELF":
            return None  # a script for the Pi's shell and kernel (the USB gadget)
        cmd = [QEMU, "-L", str(self.root), str(prog), *argv[1:]]
        if self.private_mounts:  # StateDirectory=patterntrack, writable like on the Pi
            state = self.root / "var/lib/patterntrack"
            state.mkdir(parents=True, exist_ok=True)
            script = ('mount -t tmpfs tmpfs /var/lib && mkdir /var/lib/patterntrack && '
                      'mount --bind "$0" /var/lib/patterntrack && exec "$@"')  # fmt: skip
            cmd = ["unshare", "-U", "-r", "-m", "sh", "-c", script, str(state), *cmd]
        return cmd

    def start(self, unit: str) -> None:
        for argv in self.commands(unit):
            cmd = self._argv(argv)
            if cmd is None:
                self.log.append(f"{unit}: {' '.join(argv)}: not run (needs configfs/the Pi)")
                continue
            self.log.append(f"{unit}: {' '.join(argv)}")
            self.procs[unit] = subprocess.Popen(
                cmd, stdout=subprocess.DEVNULL, stderr=open(self.root.parent / f"{unit}.log", "a")
            )

    def boot(self) -> None:
        for unit in self.order():
            self.start(unit)

    def restart(self, unit: str) -> None:
        self.stop(unit)
        self.start(unit)

    def stop(self, unit: str) -> None:
        p = self.procs.pop(unit, None)
        if p is not None and p.poll() is None:
            p.terminate()
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()

    def shutdown(self) -> None:
        for u in list(self.procs):
            self.stop(u)

    def stderr(self, unit: str) -> str:
        p = self.root.parent / f"{unit}.log"
        return p.read_text() if p.exists() else ""


FAKE_SSH = r"""#!{python}
# ssh/scp to the booted image: remote paths land in the image's root; sudo, owners and
# `systemctl restart UNIT` (asked of the test, which restarts the booted unit) as on a Pi.
import os, re, subprocess, sys, time
root, control = os.environ["FAKE_ROOT"], os.environ["FAKE_CONTROL"]
name = os.path.basename(sys.argv[0])
with open(os.path.join(control, "calls.log"), "a") as f:
    f.write(" ".join(sys.argv) + "\n")
def rooted(text):
    return re.sub(r"(?<![\w./=-])/(etc|var|usr|tmp)/", lambda m: root + m.group(0), text)
if name == "scp":
    src, dst = sys.argv[-2], sys.argv[-1]
    host, path = dst.split(":", 1)
    open(os.path.join(control, "target"), "w").write(host)
    data = open(src, "rb").read()
    open(rooted(path), "wb").write(data)
    sys.exit(0)
target, remote = sys.argv[-2], sys.argv[-1]
open(os.path.join(control, "target"), "w").write(target)
def restart(m):  # like systemctl: returns once the unit has been started again
    req = os.path.join(control, "restart-" + m.group(1))
    return f"touch {req} && while [ -e {req} ]; do sleep 0.05; done"
remote = rooted(remote)
remote = re.sub(r"sudo systemctl restart (\S+)", restart, remote)
remote = remote.replace("sudo ", "").replace("-o root -g root ", "")
sys.exit(subprocess.run(["sh", "-c", remote]).returncode)
"""


def _fake_ssh(tmp: Path, root: Path, control: Path) -> dict[str, str]:
    bindir = tmp / "bin"
    bindir.mkdir()
    for name in ("ssh", "scp"):
        p = bindir / name
        p.write_text(FAKE_SSH.replace("{python}", sys.executable, 1))
        p.chmod(0o755)
    (root / "tmp").mkdir(exist_ok=True)
    return {"PATH": f"{bindir}{os.pathsep}{os.environ['PATH']}", "FAKE_ROOT": str(root),
            "FAKE_CONTROL": str(control)}  # fmt: skip


def _serve_restarts(boot: Boot, control: Path, stop: threading.Event) -> None:
    while not stop.is_set():
        for req in control.glob("restart-*"):
            unit = req.name[len("restart-") :]
            unit = unit if unit.endswith(".service") else unit + ".service"
            boot.restart(unit)
            req.unlink()
        time.sleep(0.05)


def free_udp_port() -> int:
    import socket

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def test_flash_boot_pair_and_track_with_the_readmes_commands(tmp_path, capsys, monkeypatch):
    daemon = sim_daemon()
    if daemon is None:
        pytest.skip("no static aarch64 patterntrackd (the simulator build) under build/")
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "cfg"))
    cmds = readme_commands()
    img = make_image(tmp_path)
    port = free_udp_port()
    # The photos' size, as `calibrate intrinsics` writes it: flash fits it to 640x360.
    cam = tmp_path / "camera.json"
    cam.write_text(json.dumps(Camera.module_ir().scaled(1440, 810).to_dict()))
    (tmp_path / "id_ed25519.pub").write_text("ssh-ed25519 AAAAC3NzaTEST test@host\n")
    (tmp_path / "wifi-psk.txt").write_text("a wifi passphrase\n")

    # 3. Flash (README), with the simulator daemon standing in for the camera daemon.
    flash = substitute(cmds["flash"], {
        "raspios-lite.img": str(img), "camera.json": str(cam),
        "udp://myhost.local:9750": f"udp://127.0.0.1:{port}",
        "~/.ssh/id_ed25519.pub": str(tmp_path / "id_ed25519.pub"),
        "wifi-psk.txt": str(tmp_path / "wifi-psk.txt"),
    })  # fmt: skip
    flash += ["--daemon", str(daemon), "--allow-sim-daemon",
              "--source", "sim:/var/lib/patterntrack/sim"]  # fmt: skip
    assert cli.main(flash) == 0, capsys.readouterr().err
    out = capsys.readouterr().out
    assert "rescaled" in out and "missing: no --key" in out

    # Boot: the image's root read back, a capture folder as the camera's view.
    root = tmp_path / "root"
    root.mkdir()
    from patterntrack_cli.image_builder import DiskImage

    d = DiskImage(img)
    rdump = ["debugfs", "-R", f"rdump /etc /usr /var {root}", f"{img}?offset={d.root.start}"]
    r = subprocess.run(rdump, capture_output=True, text=True)
    assert (root / "usr/local/bin/patterntrackd").is_file(), r.stderr
    assert (root / "etc/hostname").read_text() == "patterntrack\n"
    assert (root / "etc/ssh/authorized_keys.d/pi").is_file()
    assert d.read_boot("userconf.txt").startswith(b"pi:")
    assert cli.main(["simulate", "-o", str(root / "var/lib/patterntrack/sim"), "--frames",
                     "8"]) == 0  # fmt: skip
    boot = Boot(root)
    order = boot.order()
    assert order.index("patterntrack-gadget.service") < order.index("patterntrackd.service")
    control = tmp_path / "control"
    control.mkdir()
    for k, v in _fake_ssh(tmp_path, root, control).items():
        monkeypatch.setenv(k, v)
    stop = threading.Event()
    restarts = threading.Thread(target=_serve_restarts, args=(boot, control, stop), daemon=True)
    try:
        boot.boot()
        assert any("patterntrackd-unpaired.json" in line for line in boot.log), boot.log
        restarts.start()
        capsys.readouterr()

        # 4. Pair (README): finds the unpaired module, installs the key over "ssh",
        # the unit restarts with the keyed config, the signed config is acked.
        pair = cmds["pair"] + ["--link", f"udp://0.0.0.0:{port}", "--timeout", "30"]
        rc = cli.main(pair)
        out, err = capsys.readouterr()
        assert rc == 0, f"{err}\n{boot.log}\n{boot.stderr('patterntrackd.service')}"
        assert "paired with iphone-13-pro" in out
        assert (control / "target").read_text() == "pi@patterntrack.local"
        assert (root / "etc/patterntrack/pairing.key").is_file()
        assert any("--config /etc/patterntrack/patterntrackd.json" in line for line in boot.log)
        rec = pairing_store.list_records()[0]
        assert rec["verified"] and rec["app_token"]

        # 5. Track (README): poses from the booted module's dot frames.
        rc = cli.main(cmds["track"] + ["--duration", "8", "--no-phone", "--port", "0",
                                       "--print-rate", "0"])  # fmt: skip
        out, err = capsys.readouterr()
        assert rc == 0, err
        m = re.search(r"tracked (\d+) frames in [\d.]+ s: (\d+) poses", out)
        assert m and int(m.group(2)) > 0, out + err + boot.stderr("patterntrackd.service")
    finally:
        stop.set()
        boot.shutdown()
    mounts = "private /var/lib" if boot.private_mounts else "no private mounts"
    print("\n".join(boot.log) + f"\n({mounts}) {m.group(0)}")
