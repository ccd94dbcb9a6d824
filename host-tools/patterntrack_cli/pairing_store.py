"""Pairing records: which module belongs to which phone, and the key they share.

One JSON file per module in `$XDG_CONFIG_HOME/patterntrack/pairings/<module-id>.json`
(`~/.config/patterntrack/...` when XDG_CONFIG_HOME is unset). The folder is mode
0700 and every record 0600 (it holds the pairing key). Writes are atomic (a
temporary file renamed over the old one), so a failed pairing leaves the previous
record untouched.

Record fields (format "patterntrack-pairing/1"):
  module_id, serial, product, firmware   from the module's device info
  link          how to reach it: "udp://HOST:PORT", "serial:/dev/ttyACM0", "hid:PATH"
  phone         device model name in patterns/devices.json (sets pattern and T_device_projector)
  pattern       pattern model name
  T_device_projector  {"R": 3x3, "t": [m]} projector pose in the phone's device frame
  key           pairing key, hex (authenticates host -> module messages)
  key_id        short public identifier of the key
  config        what was pushed to the module: slot, exposure, ...
  camera        the module IR camera's camera.json, when calibrated
  T_phone_ir    {"R", "t", "rms_px"} IR camera pose in the phone camera frame, when calibrated
  created, updated  ISO 8601 UTC times
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import re
import tempfile
from pathlib import Path

FORMAT = "patterntrack-pairing/1"
_ID_RE = re.compile(r"^[A-Za-z0-9._:-]{1,64}$")
_HEX_RE = re.compile(r"^[0-9a-f]{1,16}$")


class PairingStoreError(Exception):
    pass


def config_dir() -> Path:
    base = os.environ.get("XDG_CONFIG_HOME") or os.path.join(os.path.expanduser("~"), ".config")
    return Path(base) / "patterntrack"


def pairings_dir() -> Path:
    return config_dir() / "pairings"


def canonical_id(module_id: str) -> str:
    """A module id as records are named: 16 lower-case hex digits. Short or prefixed
    hex forms (`c0ffee01`, `0xC0FFEE01`) name the same module, as `pair` reads them."""
    t = module_id.strip().lower()
    t = t[2:] if t.startswith("0x") else t
    if _HEX_RE.match(t) and int(t, 16) != 0:
        return f"{int(t, 16):016x}"
    return module_id


def _file_name(module_id: str) -> str:
    module_id = canonical_id(module_id)
    if not _ID_RE.match(module_id):
        raise PairingStoreError(
            f"module id {module_id!r} has characters that cannot name a file "
            "(letters, digits, . _ : - only)"
        )
    return module_id.replace(":", "_") + ".json"


def record_path(module_id: str) -> Path:
    return pairings_dir() / _file_name(module_id)


def now_iso() -> str:
    return _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()


def save(record: dict) -> Path:
    """Write (or replace) a record atomically with owner-only permissions."""
    module_id = str(record.get("module_id", ""))
    path = record_path(module_id)
    folder = path.parent
    folder.mkdir(parents=True, exist_ok=True, mode=0o700)
    os.chmod(folder, 0o700)
    rec = dict(record)
    rec["format"] = FORMAT
    rec.setdefault("created", now_iso())
    rec["updated"] = now_iso()
    fd, tmp = tempfile.mkstemp(prefix=".pairing-", dir=folder)
    try:
        os.fchmod(fd, 0o600)
        with os.fdopen(fd, "w") as f:
            json.dump(rec, f, indent=2, sort_keys=True)
            f.write("\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def load(module_id: str) -> dict:
    path = record_path(module_id)
    if not path.is_file():
        known = ", ".join(r["module_id"] for r in list_records()) or "none"
        raise PairingStoreError(
            f"no module {canonical_id(module_id)!r} is paired (paired: {known}); "
            "run `patterntrack pair` to pair it, or `patterntrack pair --list` to see pairings"
        )
    return _read(path)


def _read(path: Path) -> dict:
    try:
        rec = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise PairingStoreError(
            f"pairing record {path} is unreadable ({e}); remove it with "
            "`patterntrack unpair` and pair the module again"
        ) from e
    if not isinstance(rec, dict) or rec.get("format") != FORMAT or "module_id" not in rec:
        raise PairingStoreError(
            f"{path} is not a pairing record of this version; pair the module again"
        )
    mode = path.stat().st_mode & 0o777
    if mode & 0o077:
        raise PairingStoreError(
            f"pairing record {path} is readable by other users (mode {mode:o}); "
            f"the key may have leaked: run `chmod 600 {path}` and pair again to make a new key"
        )
    return rec


def list_records() -> list[dict]:
    folder = pairings_dir()
    if not folder.is_dir():
        return []
    out = []
    for p in sorted(folder.glob("*.json")):
        try:
            out.append(_read(p))
        except PairingStoreError:
            continue
    return out


def counter_path(module_id: str) -> Path:
    """Last authentication counter used with the module's key (patterntrack.links keeps
    it rising across host restarts)."""
    return pairings_dir() / (_file_name(module_id)[: -len(".json")] + ".counter")


def save_counter(module_id: str, counter: int) -> None:
    p = counter_path(module_id)
    p.write_text(f"{int(counter)}\n")
    os.chmod(p, 0o600)


def remove(module_id: str) -> Path:
    path = record_path(module_id)
    if not path.is_file():
        load(module_id)  # raises the helpful "not paired" error
    path.unlink()
    counter_path(module_id).unlink(missing_ok=True)
    return path


def update(module_id: str, **fields) -> Path:
    rec = load(module_id)
    rec.update(fields)
    return save(rec)
