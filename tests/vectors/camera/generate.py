#!/usr/bin/env python3
"""Writes the camera.json test vectors in this folder (one <name>.json each).

Every vector is checked by both camera models, the SDK's C++ CameraModel
(tests/cpp/core/test_camera_model.cpp) and patterntrack.camera
(tests/python/test_camera.py):

  "description"  what the vector is about
  "text"         the camera.json text as it would be on disk
  "verdict"      "ok" or "error"
  "error"        (errors) a phrase the message must contain (it also names the file)
  "max_radius"   (ok) largest pinhole r / fisheye theta that projects
  "points"       (ok) points in the camera frame, metres
  "pixels"       (ok) their pixels, or null where the point must not project

Expected values come from the lens formulas of camera_model.h written out here in
NumPy, not from either implementation. Run from the repository root:
  .venv/bin/python tests/vectors/camera/generate.py
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parent
BASE = {"width": 640, "height": 360, "fx": 500.0, "fy": 498.0, "cx": 321.2, "cy": 178.9}


def max_radius(model: str, dist: list[float]) -> float:
    """Smallest positive root of d/dr [r radial(r)] (in s = r^2, or theta^2), capped."""
    k = dist + [0.0] * ((5 if model == "pinhole" else 4) - len(dist))
    if model == "pinhole":
        coeffs, cap = [7 * k[4], 5 * k[1], 3 * k[0], 1.0], 10.0
    else:
        coeffs, cap = [9 * k[3], 7 * k[2], 5 * k[1], 3 * k[0], 1.0], math.pi / 2
    roots = np.roots(np.trim_zeros(np.array(coeffs), "f"))
    s = [r.real for r in roots if abs(r.imag) < 1e-12 and r.real > 0]
    return min([cap] + [math.sqrt(v) for v in s])


def project(cam: dict, p: np.ndarray) -> list | None:
    X, Y, Z = p
    if Z <= 0:
        return None
    x, y = X / Z, Y / Z
    r = math.hypot(x, y)
    model, dist = cam["model"], cam["dist"]
    limit = max_radius(model, dist)
    if model == "pinhole":
        if not r < limit:
            return None
        k1, k2, p1, p2, k3 = dist + [0.0] * (5 - len(dist))
        r2 = r * r
        rad = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
        xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    else:
        th = math.atan(r)
        if not th < limit:
            return None
        k1, k2, k3, k4 = dist + [0.0] * (4 - len(dist))
        thd = th * (1 + k1 * th**2 + k2 * th**4 + k3 * th**6 + k4 * th**8)
        s = thd / r if r > 0 else 1.0
        xd, yd = x * s, y * s
    return [cam["fx"] * xd + cam["cx"], cam["fy"] * yd + cam["cy"]]


def points(seed: int, extra: list[list[float]]) -> np.ndarray:
    rng = np.random.default_rng(seed)
    p = rng.uniform([-0.6, -0.35, 0.5], [0.6, 0.35, 1.5], (12, 3))
    return np.vstack([p, np.array(extra, dtype=float).reshape(-1, 3)])


def valid(name: str, description: str, cam: dict, pts: np.ndarray, text: str | None = None):
    return name, {
        "description": description,
        "text": text if text is not None else json.dumps(cam),
        "verdict": "ok",
        "max_radius": max_radius(cam["model"], cam["dist"]),
        "points": pts.tolist(),
        "pixels": [project(cam, p) for p in pts],
    }


def invalid(name: str, description: str, text: str, error: str):
    return name, {"description": description, "text": text, "verdict": "error", "error": error}


def with_(**change) -> str:
    cam = dict(BASE, model="pinhole", dist=[])
    cam.update(change)
    return json.dumps({k: v for k, v in cam.items() if v is not ...})


def main() -> None:
    behind = [[0.0, 0.0, -1.0], [0.1, 0.0, 0.0]]  # behind the camera, in its plane
    pinhole = dict(BASE, model="pinhole", dist=[-0.28, 0.09, 5e-4, -3e-4, -0.012])
    fisheye = dict(BASE, model="fisheye", dist=[0.02, -0.01, 0.003, -0.001])
    fold = dict(BASE, model="pinhole", dist=[-0.5])
    short = dict(BASE, model="pinhole", dist=[-0.1])
    vectors = [
        valid("pinhole", "pinhole, all five coefficients", pinhole, points(1, behind)),
        valid("fisheye", "fisheye, all four coefficients", fisheye, points(2, behind)),
        valid(
            "pinhole_fold",
            "k1 = -0.5: r (1 - 0.5 r^2) stops growing at r = sqrt(2/3); past it no pixel",
            fold,
            points(3, [[0.7, 0.0, 1.0], [1.2, 0.0, 1.0], [0.0, -0.9, 1.0]]),
        ),
        valid(
            "short_dist_extra_keys",
            "one coefficient (the rest are 0) and keys the format does not know (ignored)",
            short,
            points(4, []),
            json.dumps(dict(short, serial="OV5647-1234", note={"by": "calibrate"})),
        ),
        valid("no_distortion", "pinhole, empty dist", dict(BASE, model="pinhole", dist=[]),
              points(5, behind)),  # fmt: skip
        invalid("not_json", "not JSON at all", "{not json", "not valid JSON"),
        invalid("nan", "NaN is not JSON", with_(dist=[float("nan")]), "not valid JSON"),
        invalid("array", "top level is an array", "[640, 360]", "expected a JSON object"),
        invalid("missing_keys", "height and dist missing", with_(height=..., dist=...),
                "missing key(s) height, dist"),  # fmt: skip
        invalid("width_zero", "width 0", with_(width=0), "'width' must be an integer"),
        invalid("height_fraction", "height 360.5", with_(height=360.5),
                "'height' must be an integer"),  # fmt: skip
        invalid("width_huge", "width above 65535", with_(width=70000),
                "'width' must be an integer in 1..65535"),  # fmt: skip
        invalid("width_bool", "width true", with_(width=True), "'width' must be an integer"),
        invalid("fx_negative", "fx -1", with_(fx=-1), "focal lengths must be positive"),
        invalid("fy_zero", "fy 0", with_(fy=0), "focal lengths must be positive"),
        invalid("cy_string", "cy a string", with_(cy="x"), "'cy' must be a number"),
        invalid("model_unknown", "model kannala", with_(model="kannala"), "'model' must be"),
        invalid("model_missing_type", "model a number", with_(model=3), "'model' must be"),
        invalid("dist_not_array", "dist a number", with_(dist=0.1), "'dist' must be an array"),
        invalid("dist_entry_string", "dist with a string", with_(dist=[0, "x"]),
                "'dist' entries must be numbers"),  # fmt: skip
        invalid("pinhole_six", "pinhole with 6 coefficients", with_(dist=[0] * 6), "at most 5"),
        invalid("fisheye_five", "fisheye with 5 coefficients", with_(model="fisheye", dist=[0] * 5),
                "at most 4"),  # fmt: skip
    ]  # fmt: skip
    for p in OUT.glob("*.json"):
        p.unlink()
    for name, v in vectors:
        (OUT / f"{name}.json").write_text(json.dumps(v, indent=1) + "\n")
    print(f"wrote {len(vectors)} vectors to {OUT}")


if __name__ == "__main__":
    main()
