"""What a module needs on its Raspberry Pi OS, and putting it there.

A `Plan` lists the files to install into the root filesystem (path, content, mode),
the systemd units to enable, and the boot-partition edits (`config.txt` lines for the
camera overlay and the dwc2 USB gadget controller, `cmdline.txt` modules). Two
targets apply one plan:

- `DiskImage`: an image file (MBR or GPT) edited in place without mounting or root:
  the partition table is read with `sfdisk --json`, the FAT boot partition is edited
  with mtools (`mcopy -i IMAGE@@OFFSET`), the ext4 root with `debugfs -w` on
  `IMAGE?offset=OFFSET`.
- `SshTarget`: a running module reached with `ssh`/`scp`; files are staged in a
  temporary folder and moved into place with `sudo install`, units enabled with
  `systemctl`.

The units and the USB gadget script come from the firmware's `firmware/system/`;
where each file goes is read from the units themselves (ExecStart paths,
`--config` arguments, [Install] WantedBy).

`ModuleSetup` is what flash chooses for this module: the daemon's source and link
(written as a systemd drop-in that replaces the unit's ExecStart), and for an image,
the Raspberry Pi OS first-boot set-up: the user (`userconf.txt` on the boot partition,
read by userconf-pi at first boot), ssh login keys, Wi-Fi (a NetworkManager keyfile,
the regulatory country on the kernel command line, the saved rfkill state cleared)
and the hostname. The daemon starts with a config that reads the pairing key only
once a key is installed: until then it runs unpaired (status and device info only),
so `patterntrack pair` finds a freshly flashed module; `pair --ssh` (or flash --key)
installs the key and `paired.env`, which switches the unit to the keyed config.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import subprocess
import tempfile
import uuid
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

from .elf_info import EM_AARCH64, ElfError, read_elf

SECTOR = 512
DAEMON_DEST = "/usr/local/bin/patterntrackd"
CONFIG_DEST = "/etc/patterntrack/patterntrackd.json"
BLOCK_BEGIN = "# >>> patterntrack (managed by `patterntrack flash`; edits here are replaced)"
BLOCK_END = "# <<< patterntrack"
CMDLINE_MODULES = ("dwc2", "libcomposite")
PAIRED_ENV = "/etc/patterntrack/paired.env"  # selects the keyed config once a key is in
CONFIG_VAR = "PATTERNTRACK_CONFIG"
DROP_IN_NAME = "flash.conf"
WIFI_CONNECTION = "/etc/NetworkManager/system-connections/patterntrack-wifi.nmconnection"
SSH_KEYS_DIR = "/etc/ssh/authorized_keys.d"
SSHD_DROP_IN = "/etc/ssh/sshd_config.d/patterntrack.conf"
RFKILL_DIR = "/var/lib/systemd/rfkill"
_HOSTNAME_RE = re.compile(r"^(?!-)[a-z0-9-]{1,63}(?<!-)$")
_USER_RE = re.compile(r"^[a-z_][a-z0-9_-]{0,31}$")
_COUNTRY_RE = re.compile(r"^[A-Z]{2}$")
_LINK_RE = re.compile(r"^(udp://[^\s:]+:\d{1,5}|serial:/\S+|hid:/\S+)$")
_SOURCE_RE = re.compile(r"^(libcamera(:\S+)?|sim(:/\S+)?|file:/\S+)$")
# GPT partition type GUIDs and MBR type codes of the two partitions a Pi image has.
_FAT_TYPES = {
    "b",
    "c",
    "e",
    "ebd0a0a2-b9e5-4433-87c0-68b6b72699c7",
    "c12a7328-f81f-11d2-ba4b-00a0c93ec93b",
}
_LINUX_TYPES = {
    "83",
    "0fc63daf-8483-4772-8e79-3d69d8477de4",
    "b921b045-1df0-41c3-af44-4c6f280d3fae",
}


class FlashError(Exception):
    """Something the user must fix; the message says what went wrong and what to do."""


@dataclass
class FileInstall:
    dest: str  # absolute path on the module
    data: bytes
    mode: int  # permission bits, e.g. 0o755
    what: str  # shown to the user


@dataclass
class ModuleSetup:
    """Choices for this module beyond the firmware's files (None: leave as it is)."""

    source: str = "libcamera"  # patterntrackd --source
    link: str | None = None  # patterntrackd --link; None: the unit's own (USB HID)
    allow_sim_daemon: bool = False  # install a daemon built without libcamera
    hostname: str | None = None
    user: str | None = None
    password_hash: str | None = None  # crypt(3) hash, e.g. from `openssl passwd -6`
    ssh_keys: str | None = None  # authorized_keys lines for `user`
    wifi_country: str | None = None  # ISO 3166 alpha-2, e.g. GB
    wifi_ssid: str | None = None
    wifi_psk: str | None = None

    def system_changes(self) -> list[str]:
        names = ("hostname", "user", "ssh_keys", "wifi_ssid")
        return [n for n in names if getattr(self, n) is not None]


@dataclass
class Plan:
    files: list[FileInstall] = field(default_factory=list)
    enable: list[tuple[str, str]] = field(default_factory=list)  # (unit, target wanting it)
    config_lines: list[str] = field(default_factory=list)  # config.txt block
    cmdline_modules: tuple[str, ...] = CMDLINE_MODULES
    cmdline_params: dict[str, str] = field(default_factory=dict)  # e.g. regulatory domain
    enable_ssh: bool = False
    boot_files: dict[str, bytes] = field(default_factory=dict)  # e.g. userconf.txt
    hostname: str | None = None
    unblock_wifi: bool = False
    notes: list[str] = field(default_factory=list)  # what flash decided, shown to the user
    daemon_needs: list[str] = field(default_factory=list)  # its NEEDED libraries
    missing: list[str] = field(default_factory=list)  # what the module will lack, and how


# ----------------------------------------------------------------------------- plan


def elf_machine(data: bytes) -> int | None:
    """e_machine of an ELF file, or None when `data` is not ELF."""
    if len(data) < 20 or data[:4] != b"\x7fELF":
        return None
    order = "little" if data[5] == 1 else "big"
    return int.from_bytes(data[18:20], order)


def _exec_paths(unit_text: str) -> list[str]:
    """Absolute program paths the unit runs (ExecStart, ExecStartPre, ExecStop...)."""
    out = []
    for line in unit_text.splitlines():
        m = re.match(r"\s*Exec\w*\s*=\s*(.+)", line)
        if not m:
            continue
        words = shlex.split(m.group(1))
        for w in words:
            w = w.lstrip("-@:+!")
            if w.startswith("/"):
                out.append(w)
                break
    return out


def _config_path(unit_text: str) -> str | None:
    m = re.search(r"--config[= ]+(\S+)", unit_text)
    return m.group(1) if m else None


def _wanted_by(unit_text: str) -> list[str]:
    out = []
    for line in unit_text.splitlines():
        m = re.match(r"\s*WantedBy\s*=\s*(.+)", line)
        if m:
            out += m.group(1).split()
    return out or ["multi-user.target"]


def _read_optional(path: Path | None, what: str) -> bytes | None:
    if path is None:
        return None
    try:
        return path.read_bytes()
    except OSError as e:
        raise FlashError(f"cannot read {what} {path}: {e.strerror}") from None


def _exec_start(unit_text: str) -> list[str] | None:
    for line in unit_text.splitlines():
        m = re.match(r"\s*ExecStart\s*=\s*(.+)", line)
        if m:
            return shlex.split(m.group(1))
    return None


def _with_option(argv: list[str], name: str, value: str) -> list[str]:
    """argv with `name VALUE` set (replaced when present, else appended)."""
    out = list(argv)
    if name in out:
        i = out.index(name)
        out[i + 1 : i + 2] = [value]
    else:
        out += [name, value]
    return out


def check_daemon(daemon: Path, data: bytes, setup: ModuleSetup, check_arch: bool) -> list[str]:
    """Refuse a daemon that is not for the Pi, or one without camera support unless
    asked; returns its NEEDED libraries."""
    machine = elf_machine(data)
    if machine is None:
        raise FlashError(
            f"{daemon} is not an ELF program: pass the cross-built patterntrackd (aarch64) "
            "with --daemon"
        )
    if check_arch and machine != EM_AARCH64:
        raise FlashError(
            f"{daemon} is an ELF for machine {machine}, not aarch64: the Pi Zero 2 W runs "
            "64-bit Arm; pass the cross-built patterntrackd (aarch64) with --daemon"
        )
    try:
        info = read_elf(data)
    except ElfError as e:
        raise FlashError(f"{daemon}: unreadable ELF headers ({e}); rebuild it") from None
    camera = info.needs("libcamera.so")
    if not camera and not setup.allow_sim_daemon:
        kind = "a static program" if info.interpreter is None else "linked without libcamera"
        raise FlashError(
            f"{daemon} is {kind}: it has no camera support, and on the Pi its service would "
            "restart forever. Build the camera daemon with `scripts/build.sh aarch64` "
            "(linked to the Pi's libcamera.so.0.7) and pass it with --daemon, or pass "
            "--allow-sim-daemon with --source sim:DIR|file:DIR for a module without camera"
        )
    if not camera and setup.source.startswith("libcamera"):
        raise FlashError(
            f"{daemon} has no camera support, so --source {setup.source} cannot run: give "
            "--source sim:DIR or --source file:DIR (a capture folder on the module)"
        )
    return info.needed


def _camera_for_mode(path: Path, data: bytes, cfg_obj: dict, notes: list[str]) -> bytes:
    """camera.json at the config's camera mode: as given, rescaled, or refused."""
    from patterntrack.camera import Camera, CameraError

    from .camera_mode import CameraModeError, describe_rescale, fit_to_mode

    try:
        cam = Camera.from_dict(json.loads(data), str(path))
    except (ValueError, CameraError) as e:
        raise FlashError(f"--camera {path}: {e}") from None
    mode = cfg_obj.get("camera") or {}
    w, h = int(mode.get("width", cam.width)), int(mode.get("height", cam.height))
    try:
        fitted = fit_to_mode(cam, w, h, str(path))
    except CameraModeError as e:
        raise FlashError(str(e)) from None
    if fitted is cam:
        return data
    notes.append(describe_rescale(cam, fitted, path.name))
    return (json.dumps(fitted.to_dict(), indent=2) + "\n").encode()


def _wifi_keyfile(ssid: str, psk: str) -> bytes:
    """NetworkManager keyfile (Raspberry Pi OS Bookworm and later) for a WPA-PSK network."""
    lines = [
        "[connection]", "id=patterntrack-wifi", f"uuid={uuid.uuid4()}", "type=wifi",
        "autoconnect=true", "", "[wifi]", "mode=infrastructure", f"ssid={ssid}", "",
        "[wifi-security]", "key-mgmt=wpa-psk", f"psk={psk}", "", "[ipv4]", "method=auto",
        "", "[ipv6]", "method=auto", "",
    ]  # fmt: skip
    return "\n".join(lines).encode()


def _check_setup(setup: ModuleSetup) -> None:
    if setup.link is not None and not _LINK_RE.match(setup.link):
        raise FlashError(
            f"--link {setup.link!r}: give udp://HOST:PORT (the host running `patterntrack "
            "pair`/`track`, e.g. udp://myhost.local:9750), serial:/dev/ttyGS0 or hid:/dev/hidg0"
        )
    if not _SOURCE_RE.match(setup.source):
        raise FlashError(
            f"--source {setup.source!r}: give libcamera, sim:/PATH or file:/PATH (on the module)"
        )
    if setup.hostname is not None and not _HOSTNAME_RE.match(setup.hostname):
        raise FlashError(
            f"--hostname {setup.hostname!r}: lower-case letters, digits and '-', 1-63 "
            "characters, not starting or ending with '-'"
        )
    if setup.user is not None:
        if not _USER_RE.match(setup.user):
            raise FlashError(f"--user {setup.user!r}: a lower-case Linux user name, e.g. pi")
        if setup.password_hash is None and setup.ssh_keys is None:
            raise FlashError(
                f"--user {setup.user} needs a way to log in: --password-file and/or "
                "--ssh-key (a public key, for `pair --ssh`)"
            )
    if setup.password_hash is not None and not setup.password_hash.startswith("$"):
        raise FlashError("the password hash is not a crypt(3) hash")
    if (setup.password_hash is not None or setup.ssh_keys is not None) and setup.user is None:
        raise FlashError("--password-file and --ssh-key need --user NAME")
    wifi = (setup.wifi_country, setup.wifi_ssid, setup.wifi_psk)
    if any(v is not None for v in wifi) and any(v is None for v in wifi):
        raise FlashError("Wi-Fi needs all of --wifi-country, --wifi-ssid and --wifi-psk-file")
    if setup.wifi_country is not None and not _COUNTRY_RE.match(setup.wifi_country):
        raise FlashError(
            f"--wifi-country {setup.wifi_country!r}: the two-letter ISO 3166 code, e.g. GB, US, DE"
        )
    if setup.wifi_ssid is not None and not 1 <= len(setup.wifi_ssid.encode()) <= 32:
        raise FlashError("--wifi-ssid must be 1-32 bytes")
    if setup.wifi_psk is not None and not 8 <= len(setup.wifi_psk) <= 63:
        raise FlashError("the Wi-Fi passphrase must be 8-63 characters (WPA2-PSK)")


def build_plan(
    daemon: Path,
    system_dir: Path,
    config: Path | None = None,
    camera_overlay: str = "ov5647",
    enable_ssh: bool = False,
    check_arch: bool = True,
    camera: Path | None = None,
    key: Path | None = None,
    setup: ModuleSetup | None = None,
) -> Plan:
    """Collect everything to install. Raises FlashError for a missing or wrong file.

    `config` defaults to the firmware's `system_dir/patterntrackd.json`; `camera`
    (camera.json, rescaled to the config's camera mode when that is a pure resize) and
    `key` (pairing key) go where that config's `camera.camera_file` and `key_file` say."""
    setup = setup or ModuleSetup()
    _check_setup(setup)
    try:
        daemon_bytes = daemon.read_bytes()
    except OSError as e:
        raise FlashError(
            f"cannot read the firmware binary {daemon}: {e.strerror}; build it for the Pi "
            "with `scripts/build.sh aarch64` or pass --daemon PATH"
        ) from None
    plan = Plan(enable_ssh=enable_ssh or setup.ssh_keys is not None)
    plan.daemon_needs = check_daemon(daemon, daemon_bytes, setup, check_arch)
    if not system_dir.is_dir():
        raise FlashError(f"{system_dir}: no such folder (the firmware's system files)")
    units = sorted(system_dir.glob("*.service"))
    if not units:
        raise FlashError(
            f"{system_dir} has no systemd units (*.service); pass --system-dir with the "
            "firmware's system files"
        )
    local = {p.name: p for p in system_dir.iterdir() if p.is_file()}
    placed: set[str] = set()
    daemon_dest = DAEMON_DEST
    config_dest = CONFIG_DEST
    daemon_unit: tuple[str, list[str]] | None = None
    for unit in units:
        text = unit.read_text()
        for path in _exec_paths(text):
            name = PurePosixPath(path).name
            if name == "patterntrackd":
                daemon_dest = path
                daemon_unit = (unit.name, _exec_start(text) or [path])
            elif name in local and name not in placed:
                plan.files.append(
                    FileInstall(path, local[name].read_bytes(), 0o755, f"{name} (from {unit.name})")
                )
                placed.add(name)
        if _config_path(text):
            config_dest = _config_path(text)
        plan.files.append(
            FileInstall(f"/etc/systemd/system/{unit.name}", text.encode(), 0o644, unit.name)
        )
        placed.add(unit.name)
        for target in _wanted_by(text):
            plan.enable.append((unit.name, target))
    plan.files.insert(0, FileInstall(daemon_dest, daemon_bytes, 0o755, "patterntrackd"))
    if config is None and (system_dir / "patterntrackd.json").is_file():
        config = system_dir / "patterntrackd.json"
    cfg = _read_optional(config, "--config")
    cfg_obj: dict = {}
    if cfg is not None:
        try:
            cfg_obj = json.loads(cfg)
        except ValueError as e:
            raise FlashError(f"--config {config} is not valid JSON: {e}") from None
        if not isinstance(cfg_obj, dict):
            raise FlashError(f"--config {config} is not a JSON object")
        plan.files.append(FileInstall(config_dest, cfg, 0o644, f"config ({config.name})"))
    for path, what, dest, mode in (
        (camera, "--camera", (cfg_obj.get("camera") or {}).get("camera_file"), 0o644),
        (key, "--key", cfg_obj.get("key_file"), 0o600),
    ):
        data = _read_optional(path, what)
        if data is None:
            continue
        if not dest:
            raise FlashError(
                f"{what} given but the config names no place for it "
                f"({'camera.camera_file' if what == '--camera' else 'key_file'})"
            )
        if what == "--camera":
            data = _camera_for_mode(path, data, cfg_obj, plan.notes)
        plan.files.append(FileInstall(dest, data, mode, f"{what[2:]} ({path.name})"))
    if camera is None and setup.source.startswith("libcamera"):
        plan.missing.append(
            "no --camera: the daemon refuses to start without the module's camera.json "
            "(`patterntrack calibrate intrinsics ... -o camera.json`)"
        )
    if daemon_unit is not None and cfg is not None:
        _plan_daemon_start(plan, daemon_unit, daemon_dest, config_dest, cfg_obj, key, setup)
    _plan_system(plan, setup)
    plan.config_lines = [
        "[all]",
        "camera_auto_detect=0",
        f"dtoverlay={camera_overlay}",
        "dtoverlay=dwc2,dr_mode=peripheral",
    ]
    return plan


def unpaired_config_path(config_dest: str) -> str:
    p = PurePosixPath(config_dest)
    return str(p.with_name(p.stem + "-unpaired" + p.suffix))


def _plan_daemon_start(plan, daemon_unit, daemon_dest, config_dest, cfg_obj, key, setup) -> None:
    """A drop-in replacing the daemon unit's ExecStart: the chosen source and link, and
    the config that reads the key only once one is installed."""
    unit, argv = daemon_unit
    argv = [daemon_dest, *argv[1:]]
    argv = _with_option(argv, "--source", setup.source)
    if setup.link is not None:
        argv = _with_option(argv, "--link", setup.link)
    argv = _with_option(argv, "--config", "${" + CONFIG_VAR + "}")
    unpaired = dict(cfg_obj, key_file="")
    unpaired_dest = unpaired_config_path(config_dest)
    plan.files.append(
        FileInstall(
            unpaired_dest,
            (json.dumps(unpaired, indent=2) + "\n").encode(),
            0o644,
            "config until a pairing key is installed (no key_file)",
        )
    )
    drop_in = "\n".join([
        "# Written by `patterntrack flash`: the daemon's source and link for this module, and",
        "# its config: without the pairing key until one is installed (`patterntrack pair",
        f"# --ssh` or `flash --key` write the key and {PAIRED_ENV}, which selects the config",
        "# that reads it).",
        "[Service]",
        f"Environment={CONFIG_VAR}={unpaired_dest}",
        f"EnvironmentFile=-{PAIRED_ENV}",
        "ExecStart=",
        "ExecStart=" + " ".join(shlex.quote(a) if "$" not in a else a for a in argv),
        "",
    ])  # fmt: skip
    plan.files.append(
        FileInstall(
            f"/etc/systemd/system/{unit}.d/{DROP_IN_NAME}",
            drop_in.encode(),
            0o644,
            f"{unit} drop-in (source {setup.source}, link {setup.link or 'as the unit'})",
        )
    )
    if key is not None:
        plan.files.append(
            FileInstall(PAIRED_ENV, paired_env(config_dest), 0o644, "selects the keyed config")
        )
    else:
        plan.missing.append(
            "no --key: the module starts unpaired (status only); pair it with "
            "`patterntrack pair --phone MODEL --ssh USER@HOST`, which installs a key"
        )
    if setup.link is None:
        plan.notes.append(
            f"link: as {unit} says ({argv[argv.index('--link') + 1] if '--link' in argv else '?'})"
            "; an iPhone has no USB host link to a Pi: use --link udp://HOST:9750"
        )


def paired_env(config_dest: str) -> bytes:
    return f"{CONFIG_VAR}={config_dest}\n".encode()


def _plan_system(plan: Plan, setup: ModuleSetup) -> None:
    """Raspberry Pi OS first-boot set-up: user, ssh keys, Wi-Fi, hostname."""
    if setup.user is not None and setup.password_hash is not None:
        plan.boot_files["userconf.txt"] = f"{setup.user}:{setup.password_hash}\n".encode()
    elif setup.user is not None:
        # userconf-pi wants a password; a locked one ("!") leaves only key login.
        plan.boot_files["userconf.txt"] = f"{setup.user}:!\n".encode()
    if setup.ssh_keys is not None:
        plan.files.append(
            FileInstall(
                f"{SSH_KEYS_DIR}/{setup.user}",
                setup.ssh_keys.strip().encode() + b"\n",
                0o644,
                f"ssh login keys of {setup.user}",
            )
        )
        plan.files.append(
            FileInstall(
                SSHD_DROP_IN,
                (
                    "# Written by `patterntrack flash`: login keys also in "
                    f"{SSH_KEYS_DIR}/USER (root-owned).\n"
                    f"AuthorizedKeysFile .ssh/authorized_keys {SSH_KEYS_DIR}/%u\n"
                ).encode(),
                0o644,
                "sshd: read those keys",
            )
        )
    if setup.wifi_ssid is not None:
        plan.files.append(
            FileInstall(
                WIFI_CONNECTION,
                _wifi_keyfile(setup.wifi_ssid, setup.wifi_psk or ""),
                0o600,
                f"Wi-Fi {setup.wifi_ssid!r} (NetworkManager)",
            )
        )
        plan.cmdline_params["cfg80211.ieee80211_regdom"] = setup.wifi_country or ""
        plan.unblock_wifi = True
    plan.hostname = setup.hostname


def hosts_with_hostname(hosts: str, hostname: str) -> str:
    """/etc/hosts with the 127.0.1.1 line naming `hostname` (Debian's convention)."""
    lines = [ln for ln in hosts.splitlines() if not re.match(r"\s*127\.0\.1\.1\s", ln)]
    if not any(re.match(r"\s*127\.0\.0\.1\s", ln) for ln in lines):
        lines.insert(0, "127.0.0.1\tlocalhost")
    lines.append(f"127.0.1.1\t{hostname}")
    return "\n".join(lines) + "\n"


def edit_config_txt(text: str, lines: list[str]) -> str:
    """Replace (or append) the managed block in config.txt."""
    pattern = re.compile(rf"\n?{re.escape(BLOCK_BEGIN)}\n.*?{re.escape(BLOCK_END)}\n?", re.DOTALL)
    text = pattern.sub("\n", text).rstrip("\n")
    block = "\n".join([BLOCK_BEGIN, *lines, BLOCK_END])
    return (text + "\n\n" if text else "") + block + "\n"


def edit_cmdline_txt(
    text: str, modules: tuple[str, ...], params: dict[str, str] | None = None
) -> str:
    """cmdline.txt is one line: add the modules to `modules-load=` (merging with one
    already there) right after `rootwait`, or at the end; set `params` (key=value,
    replacing the same key)."""
    words = text.split()
    if not words:
        raise FlashError("cmdline.txt is empty: this does not look like a Raspberry Pi OS boot")
    for k, v in (params or {}).items():
        words = [w for w in words if not w.startswith(k + "=")] + [f"{k}={v}"]
    have: list[str] = []
    idx = None
    for i, w in enumerate(words):
        if w.startswith("modules-load="):
            have = [m for m in w.split("=", 1)[1].split(",") if m]
            idx = i
    merged = have + [m for m in modules if m not in have]
    entry = "modules-load=" + ",".join(merged)
    if idx is not None:
        words[idx] = entry
    elif "rootwait" in words:
        words.insert(words.index("rootwait") + 1, entry)
    else:
        words.append(entry)
    return " ".join(words) + "\n"


def _run(cmd: list[str], what: str, input_bytes: bytes | None = None) -> bytes:
    tool = cmd[0]
    if shutil.which(tool) is None:
        pkg = {
            "mcopy": "mtools",
            "mtype": "mtools",
            "mdir": "mtools",
            "debugfs": "e2fsprogs",
            "sfdisk": "fdisk",
            "ssh": "openssh-client",
            "scp": "openssh-client",
        }.get(tool, tool)
        raise FlashError(f"`{tool}` is not installed: install the Debian package {pkg}")
    p = subprocess.run(cmd, input=input_bytes, capture_output=True)
    if p.returncode != 0:
        err = p.stderr.decode(errors="replace").strip().splitlines()
        raise FlashError(f"{what} failed: {err[-1] if err else f'exit status {p.returncode}'}")
    return p.stdout


# ----------------------------------------------------------------------------- image file


@dataclass
class Partition:
    start: int  # bytes
    size: int  # bytes
    type: str


class DiskImage:
    """A disk image with a FAT boot partition and an ext4 root, edited in place."""

    def __init__(self, path: Path):
        self.path = path
        if not path.is_file():
            raise FlashError(
                f"{path}: no such image file (download Raspberry Pi OS Lite, "
                "unpack the .img.xz, and pass the .img)"
            )
        if not os.access(path, os.W_OK):
            raise FlashError(f"{path}: not writable; copy it somewhere you can write")
        out = _run(["sfdisk", "--json", str(path)], f"reading the partition table of {path}")
        try:
            table = json.loads(out)["partitiontable"]
        except (ValueError, KeyError):
            raise FlashError(f"{path}: no partition table (is this a whole-disk image?)") from None
        sector = int(table.get("sectorsize", SECTOR))
        parts = [
            Partition(int(p["start"]) * sector, int(p["size"]) * sector, str(p["type"]).lower())
            for p in table.get("partitions", [])
        ]
        boot = [p for p in parts if p.type in _FAT_TYPES]
        root = [p for p in parts if p.type in _LINUX_TYPES]
        if not boot or not root:
            raise FlashError(
                f"{path}: expected a FAT boot partition and a Linux root partition, found "
                f"types {[p.type for p in parts]}; use a Raspberry Pi OS Lite image"
            )
        self.boot, self.root = boot[0], root[0]
        self._fat = f"{path}@@{self.boot.start}"
        self._ext = f"{path}?offset={self.root.start}"
        with open(path, "rb") as f:
            f.seek(self.root.start + 1024 + 56)
            if f.read(2) != b"\x53\xef":
                raise FlashError(f"{path}: the root partition is not ext4")

    # FAT boot partition (mtools)
    def read_boot(self, name: str) -> bytes | None:
        listing = _run(["mdir", "-b", "-i", self._fat, "::/"], "listing the boot partition")
        names = {PurePosixPath(line.strip()).name.lower() for line in listing.decode().splitlines()}
        if name.lower() not in names:
            return None
        return _run(["mtype", "-i", self._fat, f"::/{name}"], f"reading {name}")

    def write_boot(self, name: str, data: bytes) -> None:
        with tempfile.NamedTemporaryFile() as tmp:
            tmp.write(data)
            tmp.flush()
            _run(["mcopy", "-o", "-i", self._fat, tmp.name, f"::/{name}"], f"writing {name}")

    # ext4 root (debugfs)
    def debugfs(self, commands: list[str], write: bool = False) -> str:
        """Run debugfs commands; debugfs exits 0 even when a command fails, so its
        error lines on stderr are checked."""
        with tempfile.NamedTemporaryFile("w", suffix=".cmds") as f:
            f.write("\n".join(commands) + "\n")
            f.flush()
            cmd = ["debugfs"] + (["-w"] if write else []) + ["-f", f.name, self._ext]
            if shutil.which("debugfs") is None:
                raise FlashError("`debugfs` is not installed: install the Debian package e2fsprogs")
            p = subprocess.run(cmd, capture_output=True, text=True)
        errors = [
            line
            for line in p.stderr.splitlines()
            if line.strip() and not line.startswith("debugfs ") and "Allocated inode" not in line
        ]
        if p.returncode != 0 or errors:
            raise FlashError(f"editing the root filesystem failed: {'; '.join(errors[:3])}")
        return p.stdout

    def exists(self, path: str) -> bool:
        out = subprocess.run(
            ["debugfs", "-R", f"stat {path}", self._ext], capture_output=True, text=True
        )
        return "File not found" not in out.stderr and "Inode:" in out.stdout

    def read_root(self, path: str) -> bytes:
        p = subprocess.run(["debugfs", "-R", f"cat {path}", self._ext], capture_output=True)
        if b"File not found" in p.stderr:
            raise FlashError(f"{path} not found in the root filesystem")
        return p.stdout

    def _mkdirs(self, path: str) -> list[str]:
        cmds, parts = [], PurePosixPath(path).parts[1:]
        cur = ""
        for part in parts:
            cur += "/" + part
            if not self.exists(cur):
                cmds.append(f"mkdir {cur}")
                cmds += [f"sif {cur} uid 0", f"sif {cur} gid 0", f"sif {cur} mode 040755"]
        return cmds

    def _system_files(self, plan: Plan) -> None:
        """Files that depend on what the image holds: hostname, saved rfkill state."""
        if plan.hostname is not None:
            hosts = self.read_root("/etc/hosts").decode() if self.exists("/etc/hosts") else ""
            plan.files.append(
                FileInstall("/etc/hostname", f"{plan.hostname}\n".encode(), 0o644, "hostname")
            )
            plan.files.append(
                FileInstall(
                    "/etc/hosts", hosts_with_hostname(hosts, plan.hostname).encode(), 0o644,
                    "hosts (127.0.1.1 names the module)",
                )
            )  # fmt: skip
        if plan.unblock_wifi and self.exists(RFKILL_DIR):
            for name in self.list_dir(RFKILL_DIR):
                if name.endswith(":wlan"):
                    plan.files.append(
                        FileInstall(f"{RFKILL_DIR}/{name}", b"0\n", 0o644, "Wi-Fi not blocked")
                    )

    def list_dir(self, path: str) -> list[str]:
        out = self.debugfs([f"ls -p {path}"])
        names = []
        for line in out.splitlines():
            f = line.strip().strip("/").split("/")
            if len(f) >= 5 and f[4] not in (".", ".."):
                names.append(f[4])
        return names

    def install(self, plan: Plan, progress=None) -> None:
        self._system_files(plan)
        self._install_root(plan, progress)
        self._edit_boot(plan)
        if progress:
            progress.step(note="boot partition")

    def _install_root(self, plan: Plan, progress) -> None:
        for f in plan.files:
            cmds = self._mkdirs(str(PurePosixPath(f.dest).parent))
            with tempfile.NamedTemporaryFile() as tmp:
                tmp.write(f.data)
                tmp.flush()
                if self.exists(f.dest):
                    cmds.append(f"rm {f.dest}")
                cmds += [
                    f"write {tmp.name} {f.dest}",
                    f"sif {f.dest} mode 0{0o100000 | f.mode:o}",
                    f"sif {f.dest} uid 0",
                    f"sif {f.dest} gid 0",
                ]
                self.debugfs(cmds, write=True)
            if progress:
                progress.step(note=f.what)
        for unit, target in plan.enable:
            wants = f"/etc/systemd/system/{target}.wants"
            link = f"{wants}/{unit}"
            cmds = self._mkdirs(wants)
            if self.exists(link):
                cmds.append(f"rm {link}")
            cmds.append(f"symlink {link} /etc/systemd/system/{unit}")
            self.debugfs(cmds, write=True)

    def _edit_boot(self, plan: Plan) -> None:
        cfg = self.read_boot("config.txt")
        cmdline = self.read_boot("cmdline.txt")
        if cfg is None or cmdline is None:
            raise FlashError(
                f"{self.path}: the boot partition has no config.txt/cmdline.txt; use a "
                "Raspberry Pi OS Lite image"
            )
        self.write_boot("config.txt", edit_config_txt(cfg.decode(), plan.config_lines).encode())
        self.write_boot(
            "cmdline.txt",
            edit_cmdline_txt(cmdline.decode(), plan.cmdline_modules, plan.cmdline_params).encode(),
        )
        if plan.enable_ssh:
            self.write_boot("ssh", b"")
        for name, data in plan.boot_files.items():
            self.write_boot(name, data)


# ----------------------------------------------------------------------------- ssh


class SshTarget:
    """A running module reached over ssh (key-based login; sudo without a password)."""

    def __init__(self, target: str, port: int | None = None, ssh_opts: list[str] | None = None):
        if not re.match(r"^[A-Za-z0-9._-]+@[A-Za-z0-9._:-]+$|^[A-Za-z0-9._:-]+$", target):
            raise FlashError(f"--ssh {target!r}: give USER@HOST, e.g. pi@patterntrack.local")
        self.target = target
        self.opts = ["-o", "BatchMode=yes", "-o", "ConnectTimeout=10"] + (ssh_opts or [])
        self.port = port
        self.calls: list[list[str]] = []

    def _port(self, flag: str) -> list[str]:
        return [flag, str(self.port)] if self.port else []

    def _ssh(self, remote: str, what: str) -> bytes:
        cmd = [
            "ssh",
            *self.opts,
            *(["-p", str(self.port)] if self.port else []),
            self.target,
            remote,
        ]
        self.calls.append(cmd)
        try:
            return _run(cmd, what)
        except FlashError as e:
            raise FlashError(
                f"{e}; check that `ssh {self.target}` logs in without a password and that "
                "the user may run sudo"
            ) from None

    def _scp(self, local: str, remote: str) -> None:
        cmd = [
            "scp",
            "-q",
            *self.opts,
            *(["-P", str(self.port)] if self.port else []),
            local,
            f"{self.target}:{remote}",
        ]
        self.calls.append(cmd)
        _run(cmd, f"copying {Path(local).name} to {self.target}")

    def install(self, plan: Plan, progress=None) -> None:
        stage = self._ssh("mktemp -d /tmp/patterntrack-flash.XXXXXX", "connecting").decode().strip()
        if not stage.startswith("/tmp/"):
            raise FlashError(f"unexpected answer from {self.target}: {stage!r}")
        q = shlex.quote
        script = ["set -e"]
        with tempfile.TemporaryDirectory() as tmp:
            for i, f in enumerate(plan.files):
                local = Path(tmp) / f"{i:02d}-{PurePosixPath(f.dest).name}"
                local.write_bytes(f.data)
                self._scp(str(local), f"{stage}/{local.name}")
                script.append(
                    f"sudo install -D -o root -g root -m {f.mode:o} {q(stage + '/' + local.name)} "
                    f"{q(f.dest)}"
                )
                if progress:
                    progress.step(note=f.what)
            boot = (
                self._ssh(
                    "if [ -d /boot/firmware ]; then echo /boot/firmware; else echo /boot; fi",
                    "finding the boot partition",
                )
                .decode()
                .strip()
                or "/boot"
            )
            cfg = self._ssh(f"cat {q(boot + '/config.txt')}", "reading config.txt").decode()
            cmdline = self._ssh(f"cat {q(boot + '/cmdline.txt')}", "reading cmdline.txt").decode()
            for name, text in (
                ("config.txt", edit_config_txt(cfg, plan.config_lines)),
                (
                    "cmdline.txt",
                    edit_cmdline_txt(cmdline, plan.cmdline_modules, plan.cmdline_params),
                ),
            ):
                local = Path(tmp) / name
                local.write_text(text)
                self._scp(str(local), f"{stage}/{name}")
                script.append(f"sudo install -m 644 {q(stage + '/' + name)} {q(boot + '/' + name)}")
            if plan.enable_ssh:
                script.append("sudo systemctl enable ssh")
        script.append("sudo systemctl daemon-reload")
        units = sorted({u for u, _ in plan.enable})
        if units:
            script.append("sudo systemctl enable " + " ".join(q(u) for u in units))
        script.append(f"rm -rf {q(stage)}")
        self._ssh(" && ".join(script[1:]), "installing on the module")
        if progress:
            progress.step(note="boot configuration")

    def reboot(self) -> None:
        cmd = [
            "ssh",
            *self.opts,
            *(["-p", str(self.port)] if self.port else []),
            self.target,
            "sudo systemctl reboot",
        ]
        self.calls.append(cmd)
        subprocess.run(cmd, capture_output=True)  # the connection drops as the module reboots
