"""`patterntrack pair` / `unpair`: tie a module to this host and a phone model.

Pairing (`patterntrack pair --phone MODEL`):
  1. find the module: on the network (modules send status datagrams to the host's
     UDP port every second), on its USB serial gadget or its USB HID gadget;
  2. make a fresh 32-byte pairing key and put it on the module: `--ssh USER@HOST`
     installs it as the daemon's key_file and restarts the daemon, `--key-out FILE`
     writes it for you to install (e.g. onto the SD card);
  3. push an authenticated config (exposure, status period, streaming) and wait for
     the module's ack, which proves both ends hold the same key;
  4. store the pairing record (see pairing_store) with owner-only permissions, with a
     fresh app token: the secret your AR app presents to `track`'s pose server from
     another machine (it is not the module's key and opens nothing on the module).
Nothing is stored when the module cannot be found or refuses the key.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import secrets
import shlex
import subprocess
import tempfile
import time
from pathlib import Path

from . import pairing_store as store
from .cli import CommandError, UsageError
from .image_builder import CONFIG_VAR, PAIRED_ENV
from .module_link import (
    DEFAULT_UDP_PORT,
    LinkError,
    ModuleLink,
    module_hex,
    open_link,
    parse_module_id,
)

USB_STRING = "PatternTrack"  # manufacturer/product string the gadget sets
KEY_PATH = "/etc/patterntrack/pairing.key"
CONFIG_PATH = "/etc/patterntrack/patterntrackd.json"
PAIRED_ENV_LINE = f"{CONFIG_VAR}={CONFIG_PATH}"


def register(sub) -> None:
    p = sub.add_parser(
        "pair",
        help="pair a module with this host and a phone model (also --list, --scan)",
        description=__doc__.split("\n\n", 1)[1] if __doc__ else None,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--phone", help="phone model the module is clipped to (see --list-phones)")
    p.add_argument(
        "--link",
        default=f"udp://0.0.0.0:{DEFAULT_UDP_PORT}",
        help="where to find the module: udp://HOST:PORT (listen; default "
        f"udp://0.0.0.0:{DEFAULT_UDP_PORT}), serial:/dev/ttyACM0 or hid:PATH",
    )
    p.add_argument("--module", help="module id (hex) when several modules answer")
    p.add_argument(
        "--timeout", type=float, default=3.0, help="seconds to wait for modules (default 3)"
    )
    p.add_argument(
        "--ssh", metavar="USER@HOST", help="install the key on the module over ssh and restart it"
    )
    p.add_argument(
        "--key-out",
        type=Path,
        metavar="FILE",
        help="write the new key to FILE (mode 0600) to install as the module's key_file",
    )
    p.add_argument(
        "--exposure-us", type=int, default=0, help="exposure to push, us (0 = module default)"
    )
    p.add_argument("--slot", type=int, default=0, help="preferred emitter slot of the phone")
    p.add_argument(
        "--camera", type=Path, help="camera.json of the module IR camera to keep in the pairing"
    )
    p.add_argument(
        "--verify",
        metavar="ID",
        help="push the config of an existing pairing and confirm the module holds its key",
    )
    p.add_argument("--list", action="store_true", help="list the pairings on this host")
    p.add_argument(
        "--show-token",
        metavar="ID",
        help="print the app token of a pairing (for an AR app reaching `track` over the LAN)",
    )
    p.add_argument("--scan", action="store_true", help="list modules found on USB and the network")
    p.add_argument(
        "--list-phones", action="store_true", help="list the phone models that can be chosen"
    )
    p.set_defaults(func=run)

    u = sub.add_parser("unpair", help="forget a module's pairing on this host")
    u.add_argument("module", help="module id (hex), as `patterntrack pair --list` shows it")
    u.set_defaults(func=run_unpair)


# ----------------------------------------------------------------------------- helpers


def phone_models() -> dict:
    import patterntrack as pt

    return json.loads(Path(pt.data_path("devices.json")).read_text())["devices"]


def key_id(key: bytes) -> str:
    return hashlib.sha256(b"patterntrack-key-id" + key).hexdigest()[:8]


def usb_candidates() -> list[dict]:
    """Modules on USB: HID gadgets (hidapi) and serial gadgets (pyserial)."""
    from patterntrack.links.hid import DEFAULT_PID, DEFAULT_VID, NoDeviceError, find_devices

    found = []
    try:
        for d in find_devices(DEFAULT_VID, DEFAULT_PID):
            text = f"{d.get('manufacturer_string') or ''} {d.get('product_string') or ''}"
            if USB_STRING.lower() in text.lower():
                path = d["path"].decode() if isinstance(d["path"], bytes) else d["path"]
                found.append({"link": f"hid:{path}", "what": text.strip(),
                              "serial": d.get("serial_number") or ""})  # fmt: skip
    except (NoDeviceError, OSError):
        pass
    try:
        from serial.tools import list_ports

        for port in list_ports.comports():
            text = f"{port.manufacturer or ''} {port.product or ''} {port.description or ''}"
            ids = (port.vid, port.pid) == (DEFAULT_VID, DEFAULT_PID)
            if ids or USB_STRING.lower() in text.lower():
                found.append({"link": f"serial:{port.device}", "what": text.strip(),
                              "serial": port.serial_number or ""})  # fmt: skip
    except ImportError:
        pass
    return found


def listen(link: ModuleLink, timeout: float, want: int | None = None) -> dict[int, dict]:
    """Modules heard on `link` within `timeout` s: id -> what they said (device info,
    status). Returns early once `want` has been heard with its status."""
    from patterntrack import wire

    heard: dict[int, dict] = {}
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        r = link.recv(end - time.monotonic())
        if r is None:
            break
        m = r.message
        info = heard.setdefault(m.module_id, {"source": r.source})
        if m.type == wire.MsgType.DEVICE_INFO:
            info["device_info"] = m.payload
        elif m.type == wire.MsgType.STATUS:
            info["status"] = m.payload
        if want is not None and m.module_id == want and "status" in info:
            break
    return heard


def _describe(mid: int, info: dict) -> str:
    parts = [module_hex(mid)]
    di = info.get("device_info")
    if di is not None:
        parts.append(f"fw {di.fw_major}.{di.fw_minor}.{di.fw_patch}")
        parts.append(f"camera {di.camera_model} {di.width_px}x{di.height_px}")
    st = info.get("status")
    if st is not None:
        from patterntrack import wire

        flags = wire.StatusFlags(st.flags)
        parts.append("paired" if wire.StatusFlags.PAIRED in flags else "not paired")
        parts.append(f"{st.frame_rate_hz:.1f} fps")
    src = info["source"]
    parts.append(f"at {src[0]}:{src[1]}" if isinstance(src, tuple) else f"at {src}")
    return ", ".join(parts)


def push_config(
    link: ModuleLink, record: dict, key: bytes, timeout: float = 3.0, counter_file=None
) -> int:
    """Send the pairing's config signed with `key` (patterntrack.links.AuthenticatedSender)
    and return its counter once the module acks it as applied. Raises CommandError with
    the module's reason."""
    from patterntrack import links, wire

    mid = int(record["module_id"], 16)
    cfg = wire.Config()
    cfg.exposure_us = int(record.get("config", {}).get("exposure_us", 0))
    cfg.status_period_ms = 1000
    cfg.flags = int(wire.ConfigFlags.STREAM_ENABLED | wire.ConfigFlags.SEND_UNLIFTED)
    sender = links.AuthenticatedSender(link.inner, mid, key, counter_file)
    reasons = {
        wire.Error.AUTH_MISSING: "the module has no pairing key (key_file not set); install "
        "the key and restart patterntrackd, then run `patterntrack pair --verify "
        f"{record['module_id']}`",
        wire.Error.AUTH_BAD_TAG: "the module holds a different pairing key; install this "
        "pairing's key on it (pair again with --ssh or --key-out)",
        wire.Error.AUTH_REPLAY: "the module has seen a newer message from this key; check "
        "the host clock and pair again",
        wire.Error.WRONG_MODULE: "the module answered for another id",
    }
    for _ in range(3):
        try:
            ack = sender.send(cfg, wait_ack=True, timeout=timeout / 3)
            return int(ack.ref)
        except TimeoutError:
            continue
        except links.ModuleRejected as e:
            why = reasons.get(e.code, wire.error_name(e.code))
            raise CommandError(f"module {record['module_id']} refused the config: {why}") from e
        except (ValueError, ConnectionError, OSError) as e:
            raise CommandError(f"cannot send to module {record['module_id']}: {e}") from e
    raise CommandError(
        f"module {record['module_id']} did not acknowledge the config within {timeout:.0f} s "
        f"on {link.spec}: is it running, and can it reach this host?"
    )


def install_key_ssh(target: str, key: bytes) -> None:
    """Copy the key to the module as the daemon's key_file and restart the daemon."""
    with tempfile.NamedTemporaryFile("w", delete=False) as f:
        f.write(key.hex() + "\n")
        local = f.name
    os.chmod(local, 0o600)
    stage = f"/tmp/patterntrack-key.{secrets.token_hex(4)}"
    try:
        for cmd, what in (
            (["scp", "-q", "-o", "BatchMode=yes", local, f"{target}:{stage}"], "copying the key"),
            (
                [
                    "ssh",
                    "-o",
                    "BatchMode=yes",
                    target,
                    f"sudo install -D -m 600 -o root -g root {shlex.quote(stage)} {KEY_PATH} && "
                    f"rm -f {shlex.quote(stage)} && "
                    # A flashed module's unit reads the key once paired.env selects the
                    # keyed config (image_builder); harmless on a unit without the drop-in.
                    f"echo {PAIRED_ENV_LINE} | sudo tee {PAIRED_ENV} >/dev/null && "
                    "sudo systemctl restart patterntrackd",
                ],
                "installing the key",
            ),  # fmt: skip
        ):
            p = subprocess.run(cmd, capture_output=True, text=True)
            if p.returncode != 0:
                err = (p.stderr.strip().splitlines() or [f"exit {p.returncode}"])[-1]
                raise CommandError(
                    f"{what} on {target} failed: {err}; check that `ssh {target}` logs in "
                    "without a password and may use sudo"
                )
    finally:
        os.unlink(local)


def _camera_at_module_size(camera: dict, path: Path, device_info) -> dict:
    """The --camera model at the size the module streams (its device info), rescaled
    when that is a pure resize, refused otherwise."""
    if device_info is None:
        return camera
    from patterntrack.camera import Camera

    from .camera_mode import CameraModeError, describe_rescale, fit_to_mode

    cam = Camera.from_dict(camera, str(path))
    try:
        fitted = fit_to_mode(cam, int(device_info.width_px), int(device_info.height_px), str(path))
    except CameraModeError as e:
        raise CommandError(f"{e}; nothing was changed") from None
    if fitted is not cam:
        print(f"note: {describe_rescale(cam, fitted, path.name)}")
    return fitted.to_dict()


def write_key_file(path: Path, key: bytes) -> None:
    if path.exists():
        raise CommandError(f"{path} exists; remove it or choose another --key-out")
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(key.hex() + "\n")


# ----------------------------------------------------------------------------- commands


def run(args) -> int:
    try:
        if args.list:
            return _list()
        if args.show_token:
            rec = store.load(args.show_token)
            if not rec.get("app_token"):
                raise CommandError(
                    f"the pairing of {rec['module_id']} has no app token (paired by an older "
                    "version): pair the module again"
                )
            print(rec["app_token"])
            return 0
        if args.list_phones:
            for name, d in sorted(phone_models().items()):
                print(f"{name:<24} pattern {d['pattern']}")
            return 0
        if args.scan:
            return _scan(args)
        if args.verify:
            return _verify(args)
        return _pair(args)
    except (LinkError, store.PairingStoreError) as e:
        raise CommandError(str(e)) from e


def _list() -> int:
    recs = store.list_records()
    if not recs:
        print("no modules are paired; pair one with `patterntrack pair --phone MODEL`")
        return 0
    for r in recs:
        state = "verified" if r.get("verified") else "key not confirmed yet"
        ext = "T_phone_ir calibrated" if r.get("T_phone_ir") else "no T_phone_ir"
        print(f"{r['module_id']}  phone {r.get('phone', '?'):<20} link {r.get('link', '?')}  "
              f"key {r.get('key_id', '?')}  {state}, {ext}")  # fmt: skip
    return 0


def _scan(args) -> int:
    usb = usb_candidates()
    for c in usb:
        print(f"USB: {c['link']}  {c['what']}  serial {c['serial'] or '?'}")
    with open_link(args.link) as link:
        heard = listen(link, args.timeout)
    for mid, info in sorted(heard.items()):
        print(f"{args.link}: {_describe(mid, info)}")
    if not usb and not heard:
        raise CommandError(
            f"no module found on USB or on {args.link} within {args.timeout:.0f} s: check the "
            "module is powered, and that its patterntrackd --link sends to this host's port"
        )
    return 0


def _find(link: ModuleLink, args) -> tuple[int, dict]:
    want = parse_module_id(args.module) if args.module else None
    heard = listen(link, args.timeout, want)
    if want is not None:
        if want not in heard:
            others = ", ".join(module_hex(m) for m in heard) or "none"
            raise CommandError(
                f"module {module_hex(want)} did not answer on {link.spec} within "
                f"{args.timeout:.0f} s (heard: {others}); check its id, that it is powered, "
                "and that its --link points at this host; nothing was changed"
            )
        return want, heard[want]
    if not heard:
        raise CommandError(
            f"no module answered on {link.spec} within {args.timeout:.0f} s: check it is "
            "powered and on this network (or use --link serial:/dev/ttyACM0); nothing was changed"
        )
    if len(heard) > 1:
        raise CommandError(
            "several modules answered ("
            + "; ".join(_describe(m, i) for m, i in sorted(heard.items()))
            + "): choose one with --module ID"
        )
    mid = next(iter(heard))
    return mid, heard[mid]


def _pair(args) -> int:
    phones = phone_models()
    if not args.phone:
        raise UsageError("choose the phone model with --phone: " + ", ".join(sorted(phones)))
    if args.phone not in phones:
        raise CommandError(
            f"unknown phone model {args.phone!r}; choose one of {', '.join(sorted(phones))}"
        )
    if (args.ssh is None) == (args.key_out is None):
        raise UsageError(
            "say how the key reaches the module: --ssh USER@HOST (installs it and restarts "
            "the daemon) or --key-out FILE (you install it as the daemon's key_file)"
        )
    camera = None
    if args.camera:
        from patterntrack.camera import Camera, CameraError

        try:
            camera = Camera.load(args.camera).to_dict()
        except CameraError as e:
            raise CommandError(str(e)) from e
    with open_link(args.link) as link:
        mid, info = _find(link, args)
        key = secrets.token_bytes(32)
        dev = phones[args.phone]
        rec = {
            "module_id": module_hex(mid),
            "link": link.spec,
            "phone": args.phone,
            "pattern": dev["pattern"],
            "T_device_projector": dev["T_device_projector"],
            "key": key.hex(),
            "key_id": key_id(key),
            "app_token": secrets.token_urlsafe(24),
            "config": {"exposure_us": args.exposure_us, "slot": args.slot},
            "verified": False,
            "last_counter": 0,
        }
        di = info.get("device_info")
        if di is not None:
            rec["device"] = {
                "firmware": f"{di.fw_major}.{di.fw_minor}.{di.fw_patch}",
                "camera_model": di.camera_model,
                "size": [di.width_px, di.height_px],
            }
        old = None
        try:
            old = store.load(rec["module_id"])
        except store.PairingStoreError:
            pass
        if old:
            for k in ("camera", "T_phone_ir", "created"):
                if k in old:
                    rec[k] = old[k]
        if camera is not None:
            rec["camera"] = _camera_at_module_size(camera, args.camera, di)
        print(f"found {_describe(mid, info)}")
        if args.key_out:
            write_key_file(args.key_out, key)
            path = store.save(rec)
            print(f"wrote the pairing key to {args.key_out} (key id {rec['key_id']})")
            print(f"stored the pairing in {path}")
            print(f"app token for your AR app: {rec['app_token']}")
            print(
                f"next: install {args.key_out} on the module as the key_file of "
                "patterntrackd's config (e.g. /etc/patterntrack/pairing.key), restart "
                f"patterntrackd, then run `patterntrack pair --verify {rec['module_id']}`"
            )
            return 0
        install_key_ssh(args.ssh, key)
        print(f"installed the key on {args.ssh}; waiting for patterntrackd to restart")
        listen(link, max(args.timeout, 10.0), mid)
        rec["last_counter"] = push_config(link, rec, key, timeout=max(3.0, args.timeout))
        rec["verified"] = True
        path = store.save(rec)
        store.save_counter(rec["module_id"], rec["last_counter"])
        print(f"module {rec['module_id']} accepted the config signed with the new key")
        print(f"paired with {args.phone}; stored in {path}")
        print(f"app token for your AR app: {rec['app_token']}")
    return 0


def _verify(args) -> int:
    rec = store.load(parse_module_hex(args.verify))
    key = bytes.fromhex(rec["key"])
    link_spec = args.link if args.link != f"udp://0.0.0.0:{DEFAULT_UDP_PORT}" else rec["link"]
    with open_link(link_spec) as link:
        mid = int(rec["module_id"], 16)
        heard = listen(link, args.timeout, mid)
        if mid not in heard:
            raise CommandError(
                f"module {rec['module_id']} did not answer on {link.spec} within "
                f"{args.timeout:.0f} s: check it is powered and its --link points at this host"
            )
        counter = push_config(link, rec, key, counter_file=store.counter_path(rec["module_id"]))
    rec["last_counter"] = counter
    rec["verified"] = True
    path = store.save(rec)
    print(f"module {rec['module_id']} holds the pairing key {rec['key_id']}; updated {path}")
    return 0


def parse_module_hex(text: str) -> str:
    try:
        return module_hex(parse_module_id(text))
    except LinkError as e:
        raise CommandError(str(e)) from e


def run_unpair(args) -> int:
    try:
        path = store.remove(parse_module_hex(args.module))
    except store.PairingStoreError as e:
        raise CommandError(str(e)) from e
    print(f"forgot module {parse_module_hex(args.module)} ({path} removed)")
    print(
        "the module still holds the key: remove its key_file (or pair it again) so this "
        "host's old key stops working"
    )
    return 0
