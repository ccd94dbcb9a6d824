"""PatternTrack SDK: 6-DOF poses of peer AR devices from the LiDAR dots they project.

Frames and units (everywhere in this package): SI units (metres, seconds,
radians); camera and emitter frames are x right, y down, z forward (OpenCV).
A pose (R, t) of frame B in frame A maps x_A = R @ x_B + t.
"""

from __future__ import annotations

from pathlib import Path

from . import _core
from ._core import PatternModel, PatternModelError

__all__ = ["PatternModel", "PatternModelError", "builtin_patterns", "data_path"]


def _find_patterns_dir() -> Path:
    """Installed wheels carry the models in patterntrack/patterns; an editable
    install from a source checkout reads them from the repository's patterns/."""
    here = Path(__file__).resolve().parent
    for candidate in (here / "patterns", here.parents[2] / "patterns"):
        if (candidate / "iphone-lidar.json").is_file():
            return candidate
    raise ImportError(f"patterntrack: pattern models not found next to {here}")


_PATTERNS_DIR = _find_patterns_dir()


def data_path(name: str) -> Path:
    """Path of a data file shipped with the package (pattern models, device models)."""
    return _PATTERNS_DIR / name


def builtin_patterns() -> list[str]:
    """Names accepted by PatternModel.builtin()."""
    return sorted(p.stem for p in _PATTERNS_DIR.glob("*.json") if p.stem != "devices")


def _builtin(name: str, phase: str | None = None) -> PatternModel:
    path = _PATTERNS_DIR / f"{name}.json"
    if name == "devices" or not path.is_file():
        raise ValueError(
            f"no built-in pattern model named {name!r}; available: {', '.join(builtin_patterns())}"
        )
    if phase is not None:
        return PatternModel.from_file(str(path), phase)
    model = PatternModel.from_file(str(path))
    return model.select("all") if "all" in model.phases else model


PatternModel.builtin = staticmethod(_builtin)
PatternModel.builtin.__doc__ = (
    "Load a pattern model shipped with the package, e.g. 'iphone-lidar'. By default the "
    "emitter as it is: the whole lattice ('all', every emission phase) when the file lists "
    "it, so frames of any phase or mix match; `phase` selects one (e.g. 'rows-2-6-10-14')."
)

from ._core import DeviceModel, PoseEstimate, PoseOptions, Tracker, estimate_pose  # noqa: E402
from .pose import builtin_devices  # noqa: E402

__all__ += [
    "estimate_pose",
    "Tracker",
    "PoseEstimate",
    "PoseOptions",
    "DeviceModel",
    "builtin_devices",
]

del _core
