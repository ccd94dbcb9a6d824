"""Capture folders: one on-disk format for the simulator, recorder, replayer and
the firmware's file source. The rule both readers (this one and
firmware/src/sources/capture_folder.cpp) follow is docs/capture-folder.md; the
shared cases are tests/vectors/capture-folders/.

Layout
------
::

    camera.json               intrinsics, see patterntrack.camera (required)
    frames/NNNNNN.png         8- or 16-bit single-channel IR frame, width x height of
                              camera.json (required for every frame index)
    frames/NNNNNN.depth.png   optional: uint16 depth in millimetres, registered to the
                              IR frame: same width x height, value = Z (distance along
                              the IR camera's optical axis) of the surface seen at that
                              pixel; 0 = no depth
    frames/NNNNNN.plane.json  optional: {"n": [nx, ny, nz], "d": d}: the surface
                              n . x = d in the IR camera frame, metres, |n| = 1
    frames/NNNNNN.json        optional: metadata and (from the simulator) truth

NNNNNN is the frame index, zero-padded to 6 digits (more digits, no leading zero,
from a million on); indices need not be contiguous and are read in increasing
order. Hidden files (".name") are ignored; any other entry of frames/ makes the
folder unusable (CaptureError when opened). A frame whose files break the rule
(companion files without the frame PNG, a depth map of another size, |n| != 1,
...) raises CaptureError when that frame is read.

Frame metadata (frames/NNNNNN.json)
-----------------------------------
An object; every key is optional for readers, the simulator and recorder write::

    "format":      "patterntrack-frame/1"
    "index":       frame index (int)
    "timestamp_s": module clock at the start of the first row's exposure, s
    "exposure_s":  per-row exposure time, s (0 .. 1000)
    "row_time_s":  rolling-shutter line time (row r starts r * row_time_s later), s (0 .. 1)
    "slot":        emitter time slot the frame was captured in (int)
    "analog_gain", "bits": sensor settings of the frame

Truth (simulator only): ``"truth"``, an object::

    "source": "patterntrack.sim", "scene": name, "seed": int, "scene_time_s": s
    "T_world_viewer": {"R": 3x3, "t": 3}        viewer IR camera in the scene's world
    "plane": {"n", "d"}                          true surface, IR camera frame
    "flags": {"partial": bool, "collision": bool, "own_pattern": bool,
              "occluded": bool, "noise": bool, "outliers": bool}
    "outliers": [[u, v], ...]                    pixels of stray spots (not pattern dots)
    "peers": [ {                                 every pattern that reaches the image
        "id": "peer-1" | "own" | "peer-2" ...,
        "role": "peer" | "own" | "collision",   own = the viewer phone's own LiDAR
        "pattern": "iphone-lidar", "slot": int,
        "T_viewer_projector": {"R": 3x3, "t": 3}  x_viewer = R x_projector + t, metres
        "lit_rows": [first, last] | null          rows lit by the pulse (partial patterns)
        "dots": {                                  K visible dots (centre inside the image,
                                                   some light reaching it), parallel lists
            "ids": [int],                          index into PatternModel.rays
            "pixels": [[u, v]],                    projection of the dot centre (geometry)
            "centroids": [[u, v]],                 noise-free centroid of the rendered spot
            "points": [[x, y, z]],                 dot centre, IR camera frame, metres
            "peak_snr": [float],                   peak signal / noise (see sim.render)
            "peak_e": [float],                     peak electrons of the spot
            "saturated": [bool]}                   the spot's peak pixel clipped
      } ]

``truth_peers(meta)`` parses that into numpy arrays.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from .camera import Camera, CameraError

__all__ = [
    "CaptureError",
    "Frame",
    "Capture",
    "CaptureWriter",
    "PeerTruth",
    "truth_peers",
    "FRAME_FORMAT",
]

FRAME_FORMAT = "patterntrack-frame/1"
_NAME = re.compile(r"^(\d{6}|[1-9]\d{6,18})(\.png|\.depth\.png|\.plane\.json|\.json)$")
# Checked metadata keys: (lowest, highest) finite value.
_META_RANGES = {
    "timestamp_s": (-9.2e9, 9.2e9),
    "exposure_s": (0.0, 1000.0),
    "row_time_s": (0.0, 1.0),
}
_PNG_SIG = b"\x89PNG\r\n\x1a\n"


class CaptureError(ValueError):
    """A missing, truncated or inconsistent capture folder; names the file and problem."""


@dataclass
class Frame:
    """One frame of a capture folder."""

    index: int
    image: np.ndarray  # (H, W) uint8 or uint16
    depth_mm: np.ndarray | None = None  # (H, W) uint16, 0 = none
    plane: dict | None = None  # {"n": (3,) ndarray, "d": float}, IR camera frame
    meta: dict = field(default_factory=dict)

    @property
    def timestamp_s(self) -> float | None:
        return self.meta.get("timestamp_s")

    def depth_m(self) -> np.ndarray | None:
        """Depth as float metres with NaN for 'no depth'."""
        if self.depth_mm is None:
            return None
        d = self.depth_mm.astype(np.float64) / 1000.0
        d[self.depth_mm == 0] = np.nan
        return d


def _read_png(path: Path, rel: str) -> np.ndarray:
    try:
        data = path.read_bytes()
    except OSError as e:
        raise CaptureError(f"{rel}: cannot read: {e.strerror or e}") from None
    if not data.startswith(_PNG_SIG):
        raise CaptureError(f"{rel}: not a PNG file")
    if b"IEND" not in data[-12:]:
        raise CaptureError(f"{rel}: corrupt or truncated PNG (no IEND chunk at the end)")
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise CaptureError(f"{rel}: corrupt or truncated PNG (cannot be decoded)")
    return img


def _read_json(path: Path, rel: str):
    try:
        return json.loads(path.read_text())
    except OSError as e:
        raise CaptureError(f"{rel}: cannot read: {e.strerror or e}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        msg = f"{e.msg} at line {e.lineno}" if isinstance(e, json.JSONDecodeError) else str(e)
        raise CaptureError(f"{rel}: not valid JSON ({msg})") from None


def _check_plane(obj, rel: str) -> dict:
    if not isinstance(obj, dict) or "n" not in obj or "d" not in obj:
        raise CaptureError(f'{rel}: expected {{"n": [nx, ny, nz], "d": d}}')
    try:
        n = np.asarray(obj["n"], dtype=np.float64)
        d = float(obj["d"])
    except (TypeError, ValueError):
        raise CaptureError(f"{rel}: 'n' must be 3 numbers and 'd' a number") from None
    if n.shape != (3,) or not np.isfinite(n).all() or not math.isfinite(d):
        raise CaptureError(f"{rel}: 'n' must be 3 finite numbers and 'd' finite")
    if abs(np.linalg.norm(n) - 1.0) > 1e-6:  # d is metres only along a unit normal
        raise CaptureError(f"{rel}: 'n' must be a unit vector (|n| = {np.linalg.norm(n):.6g})")
    return {"n": n, "d": d}


class Capture:
    """Reader of a capture folder. Opening checks camera.json and the file set;
    frames are decoded and checked when read (``check()`` reads them all)."""

    def __init__(self, path) -> None:
        self.path = Path(path)
        if not self.path.is_dir():
            raise CaptureError(f"{self.path}: not a capture folder (no such directory)")
        cam_path = self.path / "camera.json"
        if not cam_path.is_file():
            raise CaptureError(f"{cam_path}: missing (every capture folder needs camera.json)")
        try:
            self.camera = Camera.load(cam_path)
        except CameraError as e:
            raise CaptureError(str(e)) from None
        fdir = self.path / "frames"
        if not fdir.is_dir():
            raise CaptureError(f"{fdir}: missing frames/ directory")
        parts: dict[int, set] = {}
        for p in sorted(fdir.iterdir()):
            if p.name.startswith("."):
                continue
            m = _NAME.match(p.name)
            if not m or not p.is_file():
                raise CaptureError(
                    f"{self._rel(p)}: unexpected entry (frames/ holds NNNNNN.png, "
                    ".depth.png, .plane.json and .json files only, docs/capture-folder.md)"
                )
            parts.setdefault(int(m.group(1)), set()).add(m.group(2))
        if not parts:
            raise CaptureError(f"{self._rel(fdir)}: no NNNNNN.png frames")
        self.indices = sorted(parts)
        self._parts = parts

    def _rel(self, p: Path) -> str:
        try:
            return str(p.relative_to(self.path.parent))
        except ValueError:
            return str(p)

    def __len__(self) -> int:
        return len(self.indices)

    def __iter__(self) -> Iterator[Frame]:
        for i in self.indices:
            yield self.frame(i)

    def _file(self, index: int, suffix: str) -> Path:
        return self.path / "frames" / f"{index:06d}{suffix}"

    def frame(self, index: int) -> Frame:
        """Read and check frame `index`."""
        if index not in self._parts:
            raise CaptureError(f"{self.path}: no frame {index}")
        kinds = self._parts[index]
        cam = self.camera
        p = self._file(index, ".png")
        rel = self._rel(p)
        if ".png" not in kinds:
            raise CaptureError(f"{rel}: missing (its frame has other files but no image)")
        img = _read_png(p, rel)
        if img.ndim != 2:
            raise CaptureError(
                f"{rel}: not a greyscale PNG without alpha ({img.shape[2]} channels)"
            )
        if img.dtype not in (np.uint8, np.uint16):
            raise CaptureError(f"{rel}: must be 8- or 16-bit, got {img.dtype}")
        if img.shape != (cam.height, cam.width):
            raise CaptureError(
                f"{rel}: size {img.shape[1]}x{img.shape[0]} differs from camera.json "
                f"{cam.width}x{cam.height}"
            )
        depth = plane = None
        meta: dict = {}
        if ".depth.png" in kinds:
            p = self._file(index, ".depth.png")
            rel = self._rel(p)
            depth = _read_png(p, rel)
            if depth.ndim != 2 or depth.dtype != np.uint16:
                raise CaptureError(f"{rel}: depth must be 16-bit greyscale millimetres")
            if depth.shape != img.shape:
                raise CaptureError(
                    f"{rel}: size {depth.shape[1]}x{depth.shape[0]} is not the IR frame's "
                    f"{cam.width}x{cam.height} (depth must be registered to the IR frame)"
                )
        if ".plane.json" in kinds:
            p = self._file(index, ".plane.json")
            plane = _check_plane(_read_json(p, self._rel(p)), self._rel(p))
        if ".json" in kinds:
            p = self._file(index, ".json")
            rel = self._rel(p)
            meta = _read_json(p, rel)
            if not isinstance(meta, dict):
                raise CaptureError(f"{rel}: frame metadata must be a JSON object")
            for k, (lo, hi) in _META_RANGES.items():
                v = meta.get(k)
                if v is None:
                    continue
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                    raise CaptureError(f"{rel}: '{k}' must be a finite number, got {v!r}")
                if not lo <= v <= hi:
                    raise CaptureError(f"{rel}: '{k}' out of range ({lo:g} .. {hi:g})")
            if "index" in meta and (isinstance(meta["index"], bool) or meta["index"] != index):
                raise CaptureError(
                    f"{rel}: 'index' is {meta['index']!r}, the file name says {index}"
                )
            if "truth" in meta:
                try:
                    truth_peers(meta)
                except ValueError as e:
                    raise CaptureError(f"{rel}: bad truth: {e}") from None
        return Frame(index, img, depth, plane, meta)

    def check(self) -> int:
        """Read every frame (raises CaptureError on the first problem); returns the count."""
        for _ in self:
            pass
        return len(self)


class CaptureWriter:
    """Writes a capture folder. Refuses a non-empty folder unless overwrite=True
    (then it only replaces camera.json and frames/)."""

    def __init__(self, path, camera: Camera, overwrite: bool = False) -> None:
        self.path = Path(path)
        self.camera = camera
        fdir = self.path / "frames"
        if self.path.exists() and not self.path.is_dir():
            raise CaptureError(f"{self.path}: exists and is not a directory")
        if fdir.is_dir() and any(fdir.iterdir()):
            if not overwrite:
                raise CaptureError(f"{fdir}: already holds frames (use overwrite)")
            for p in fdir.iterdir():
                if p.is_file() and _NAME.match(p.name):
                    p.unlink()
        fdir.mkdir(parents=True, exist_ok=True)
        camera.save(self.path / "camera.json")
        self.count = 0

    def write(
        self,
        index: int,
        image: np.ndarray,
        depth_mm: np.ndarray | None = None,
        plane: dict | None = None,
        meta: dict | None = None,
    ) -> None:
        """Write one frame; checks shapes and types against camera.json first."""
        cam = self.camera
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or index < 0:
            raise ValueError(f"frame index must be a non-negative integer, got {index!r}")
        image = np.asarray(image)
        if image.dtype not in (np.uint8, np.uint16) or image.shape != (cam.height, cam.width):
            raise ValueError(
                f"frame {index}: image must be uint8/uint16 of shape {(cam.height, cam.width)}, "
                f"got {image.dtype} {image.shape}"
            )
        base = self.path / "frames" / f"{int(index):06d}"
        if not cv2.imwrite(str(base) + ".png", image):
            raise CaptureError(f"{base}.png: cannot write")
        if depth_mm is not None:
            depth_mm = np.asarray(depth_mm)
            if depth_mm.dtype != np.uint16 or depth_mm.shape != image.shape:
                raise ValueError(f"frame {index}: depth must be uint16 of shape {image.shape}")
            if not cv2.imwrite(str(base) + ".depth.png", depth_mm):
                raise CaptureError(f"{base}.depth.png: cannot write")
        if plane is not None:
            pl = _check_plane(plane, f"frame {index} plane")
            text = json.dumps({"n": pl["n"].tolist(), "d": pl["d"]})
            Path(str(base) + ".plane.json").write_text(text + "\n")
        if meta is not None:
            out = {"format": FRAME_FORMAT, "index": int(index)}
            out.update(meta)
            Path(str(base) + ".json").write_text(json.dumps(out, separators=(",", ":")) + "\n")
        self.count += 1


@dataclass
class PeerTruth:
    """One pattern's truth in a simulated frame (see module docstring)."""

    id: str
    role: str
    pattern: str
    slot: int | None
    R: np.ndarray  # (3, 3) T_viewer_projector rotation
    t: np.ndarray  # (3,) metres
    ids: np.ndarray  # (K,) int model dot ids
    pixels: np.ndarray  # (K, 2)
    centroids: np.ndarray  # (K, 2)
    points: np.ndarray  # (K, 3) viewer frame, metres
    peak_snr: np.ndarray  # (K,)
    peak_e: np.ndarray  # (K,)
    saturated: np.ndarray  # (K,) bool
    lit_rows: tuple | None


def truth_peers(meta: dict) -> list[PeerTruth]:
    """Parse meta["truth"]["peers"] into PeerTruth records (ValueError if malformed)."""
    truth = meta.get("truth")
    if not isinstance(truth, dict):
        raise ValueError("no 'truth' object")
    peers = truth.get("peers", [])
    if not isinstance(peers, list):
        raise ValueError("'peers' must be a list")
    out = []
    for i, p in enumerate(peers):
        if not isinstance(p, dict):
            raise ValueError(f"peers[{i}] must be an object")
        try:
            T = p["T_viewer_projector"]
            R = np.asarray(T["R"], dtype=np.float64)
            t = np.asarray(T["t"], dtype=np.float64)
            d = p["dots"]
            ids = np.asarray(d["ids"], dtype=np.int64).reshape(-1)
            K = len(ids)

            def arr(key, cols, dtype=np.float64, d=d, K=K):
                a = np.asarray(d.get(key, np.zeros((K, cols)) if cols else np.zeros(K)), dtype)
                return a.reshape(K, cols) if cols else a.reshape(K)

            rec = PeerTruth(
                id=str(p["id"]),
                role=str(p.get("role", "peer")),
                pattern=str(p.get("pattern", "iphone-lidar")),
                slot=p.get("slot"),
                R=R,
                t=t,
                ids=ids,
                pixels=arr("pixels", 2),
                centroids=arr("centroids", 2),
                points=arr("points", 3),
                peak_snr=arr("peak_snr", 0),
                peak_e=arr("peak_e", 0),
                saturated=arr("saturated", 0, bool),
                lit_rows=tuple(p["lit_rows"]) if p.get("lit_rows") else None,
            )
        except (KeyError, TypeError, ValueError) as e:
            raise ValueError(f"peers[{i}]: {type(e).__name__}: {e}") from None
        if R.shape != (3, 3) or t.shape != (3,):
            raise ValueError(f"peers[{i}]: T_viewer_projector must have R 3x3 and t 3")
        out.append(rec)
    return out
