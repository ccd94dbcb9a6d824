"""`patterntrack flash`: put the module firmware on a Raspberry Pi OS image or a running Pi."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

from .cli import CommandError, UsageError
from .elf_info import ElfError, read_elf
from .image_builder import (
    EM_AARCH64,
    DiskImage,
    FlashError,
    ModuleSetup,
    SshTarget,
    build_plan,
)
from .progress import Progress

REPO = Path(__file__).resolve().parents[2]


def register(sub) -> None:
    p = sub.add_parser(
        "flash",
        help="install the module firmware into a Raspberry Pi OS image or onto a Pi over ssh",
        description="Offline: edit a Raspberry Pi OS Lite image file in place (no mounting, "
        "no root): install patterntrackd, its config, the systemd units and the USB gadget "
        "set-up, and add the camera overlay and dwc2 gadget entries to config.txt and "
        "cmdline.txt. Online (--ssh): copy and enable the same on a running module.",
    )
    p.add_argument("image", nargs="?", type=Path, help="Raspberry Pi OS Lite .img file to edit")
    p.add_argument(
        "--ssh", metavar="USER@HOST", help="install onto a running module over ssh instead"
    )
    p.add_argument("--port", type=int, help="ssh port (default 22)")
    p.add_argument(
        "--daemon",
        type=Path,
        help="the aarch64 patterntrackd binary (default: the cross build under build/)",
    )
    p.add_argument(
        "--system-dir",
        type=Path,
        default=REPO / "firmware" / "system",
        help="the firmware's systemd units and gadget script (default firmware/system)",
    )
    p.add_argument(
        "--config",
        type=Path,
        help="patterntrackd config to install (default firmware/system/patterntrackd.json)",
    )
    p.add_argument(
        "--camera",
        type=Path,
        help="the module's camera.json (from `calibrate intrinsics`), installed where the "
        "config's camera.camera_file says",
    )
    p.add_argument(
        "--key",
        type=Path,
        help="pairing key from `pair --key-out`, installed (0600) as the config's key_file",
    )
    p.add_argument(
        "--camera-overlay",
        default="ov5647",
        help="device-tree overlay of the IR camera sensor for config.txt (default ov5647)",
    )
    p.add_argument(
        "--allow-sim-daemon",
        action="store_true",
        help="install a patterntrackd built without libcamera (a module without camera: "
        "needs --source sim:DIR or file:DIR)",
    )
    p.add_argument(
        "--source",
        default="libcamera",
        help="patterntrackd --source on the module (default libcamera)",
    )
    p.add_argument(
        "--link",
        help="patterntrackd --link: udp://HOST:PORT sends to the host running pair/track "
        "(e.g. udp://myhost.local:9750; an iPhone needs this, it has no USB host link to a "
        "Pi); default: the unit's own (USB HID gadget)",
    )
    g = p.add_argument_group("Raspberry Pi OS first boot (image only)")
    g.add_argument("--hostname", help="the module's hostname, e.g. patterntrack")
    g.add_argument("--user", help="login user created at first boot, e.g. pi")
    g.add_argument(
        "--password-file", type=Path, help="file holding --user's password (hashed here)"
    )
    g.add_argument(
        "--ssh-key",
        type=Path,
        help="public key (e.g. ~/.ssh/id_ed25519.pub) --user logs in with; enables ssh",
    )
    g.add_argument("--wifi-country", help="Wi-Fi regulatory country, ISO 3166 code, e.g. GB")
    g.add_argument("--wifi-ssid", help="Wi-Fi network name")
    g.add_argument("--wifi-psk-file", type=Path, help="file holding the Wi-Fi passphrase")
    p.add_argument(
        "--enable-ssh", action="store_true", help="also enable the ssh server on first boot"
    )
    p.add_argument("--reboot", action="store_true", help="with --ssh: reboot the module when done")
    p.add_argument(
        "--dry-run", action="store_true", help="print what would be installed, change nothing"
    )
    p.set_defaults(func=run)


def find_daemon() -> Path:
    """The aarch64 patterntrackd from a cross build in build/<config>/firmware/: one
    linked to libcamera (`scripts/build.sh aarch64`) before any other."""
    found = []
    for cand in sorted((REPO / "build").glob("*/firmware/patterntrackd")):
        try:
            info = read_elf(cand.read_bytes())
        except (OSError, ElfError):
            continue
        if info.machine == EM_AARCH64:
            found.append((not info.needs("libcamera.so"), cand))
    if not found:
        raise CommandError(
            "no aarch64 patterntrackd found under build/*/firmware/: build it with "
            "`scripts/build.sh aarch64`, or pass --daemon PATH"
        )
    return min(found)[1]


def _read_secret(path: Path | None, what: str) -> str | None:
    if path is None:
        return None
    try:
        text = path.read_text().strip("\r\n")
    except OSError as e:
        raise CommandError(f"cannot read {what} {path}: {e.strerror}") from None
    if not text:
        raise CommandError(f"{what} {path} is empty")
    return text


def hash_password(password: str) -> str:
    """SHA-512 crypt(3) hash, as userconf.txt wants (`openssl passwd -6`)."""
    if shutil.which("openssl") is None:
        raise CommandError(
            "`openssl` is not installed (Debian package openssl): it hashes --password-file"
        )
    p = subprocess.run(["openssl", "passwd", "-6", "-stdin"], input=password + "\n",
                       capture_output=True, text=True)  # fmt: skip
    if p.returncode != 0 or not p.stdout.startswith("$6$"):
        raise CommandError(f"hashing the password failed: {p.stderr.strip()}")
    return p.stdout.strip()


def module_setup(args) -> ModuleSetup:
    password = _read_secret(args.password_file, "--password-file")
    keys = _read_secret(args.ssh_key, "--ssh-key")
    if keys is not None and "PRIVATE KEY" in keys:
        raise UsageError(f"--ssh-key {args.ssh_key} is a private key: give the .pub file")
    return ModuleSetup(
        source=args.source,
        link=args.link,
        allow_sim_daemon=args.allow_sim_daemon,
        hostname=args.hostname,
        user=args.user,
        password_hash=hash_password(password) if password is not None else None,
        ssh_keys=keys,
        wifi_country=args.wifi_country,
        wifi_ssid=args.wifi_ssid,
        wifi_psk=_read_secret(args.wifi_psk_file, "--wifi-psk-file"),
    )


def run(args) -> int:
    if (args.image is None) == (args.ssh is None):
        raise UsageError(
            "give an image file to edit (patterntrack flash pi.img) or a module to reach "
            "(patterntrack flash --ssh pi@HOST), not both"
        )
    if args.reboot and not args.ssh:
        raise UsageError("--reboot only applies with --ssh")
    setup = module_setup(args)
    if args.ssh and setup.system_changes():
        raise UsageError(
            f"{', '.join('--' + n.replace('_', '-') for n in setup.system_changes())}: only "
            "for an image (first boot); on a running Pi use raspi-config"
        )
    daemon = args.daemon or find_daemon()
    try:
        plan = build_plan(
            daemon,
            args.system_dir,
            args.config,
            args.camera_overlay,
            args.enable_ssh,
            camera=args.camera,
            key=args.key,
            setup=setup,
        )
        target = DiskImage(args.image) if args.image else SshTarget(args.ssh, args.port)
    except FlashError as e:
        raise CommandError(str(e)) from e
    where = str(args.image) if args.image else args.ssh
    print(f"firmware for {where}:")
    for f in plan.files:
        print(f"  {f.dest:<44} {f.mode:04o} {len(f.data):>9} bytes  {f.what}")
    for unit, tgt in plan.enable:
        print(f"  enable {unit} (wanted by {tgt})")
    print("  config.txt: " + "; ".join(plan.config_lines[1:]))
    print("  cmdline.txt: modules-load=" + ",".join(plan.cmdline_modules)
          + "".join(f" {k}={v}" for k, v in plan.cmdline_params.items()))  # fmt: skip
    for name in plan.boot_files:
        print(f"  boot partition: {name}")
    if plan.hostname:
        print(f"  hostname: {plan.hostname} (/etc/hostname, /etc/hosts)")
    needs = ", ".join(plan.daemon_needs) or "none (static)"
    print(f"  patterntrackd needs: {needs}")
    for note in plan.notes:
        print(f"note: {note}")
    for what in plan.missing:
        print(f"missing: {what}")
    if args.dry_run:
        print("dry run: nothing changed")
        return 0
    try:
        with Progress(len(plan.files) + 1, "installing") as bar:
            target.install(plan, bar)
        if isinstance(target, DiskImage):
            for f in plan.files:
                if target.read_root(f.dest) != f.data:
                    raise FlashError(f"read-back of {f.dest} does not match what was written")
            print(f"verified {len(plan.files)} files by reading them back from {args.image}")
            print("next: write the image to a microSD card (e.g. `dd` or Raspberry Pi Imager)")
        else:
            if args.reboot:
                target.reboot()
                print(f"rebooting {args.ssh}")
            else:
                print("reboot the module to load the camera overlay and the USB gadget")
    except FlashError as e:
        raise CommandError(f"{e} (the target may be partly updated; run flash again)") from e
    return 0
