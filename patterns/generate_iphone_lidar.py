#!/usr/bin/env python3
"""Writes the built-in models of Apple's rear LiDAR dot pattern into patterns/.

- iphone-lidar.json: the emitter as measured. The published geometry with the
  minigrid steps (gap sizes) and a turn of every minigrid refitted to two real IR
  photos of the pattern (FITTED below, with its provenance).
- iphone-lidar-published.json: the published estimates (PatternTrack, CHI '25; see
  docs/pattern.md), no minigrid turn.

The geometry itself (parameters -> plane points -> unit rays, phases, squares, the
file layout) lives in sdk/python/patterntrack/pattern_geometry.py; this script only
holds the numbers and their provenance, so a refined model is new data here.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def _load_geometry():
    """patterntrack.pattern_geometry from the source tree (no build needed)."""
    path = HERE.parent / "sdk" / "python" / "patterntrack" / "pattern_geometry.py"
    spec = importlib.util.spec_from_file_location("pattern_geometry", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


pg = _load_geometry()

DESCRIPTION = (
    "Apple rear LiDAR (iPhone 12 Pro and later Pro, iPad Pro): 940 nm, 576-dot lattice of "
    "nine 4 x 16 minigrids, emitted in four phases of 144 dots (rows r mod 4 of every "
    "minigrid)."
)

# The published estimates (PatternTrack, CHI '25), pitch units.
PUBLISHED = {
    "dx": 1.0,
    "dy": 0.62,
    "x0": -1.65,
    "y0": -4.0,
    "minigrid_step_x": 4.26,
    "minigrid_step_y": 8.3,
    "sphere_scale": 0.0635,
}

# Refit to the two shared real photos (ipad_Infrared_01.png and _02.png, 640 x 480,
# an iPad Pro's pattern on a floor) with
#   patterntrack calibrate pattern ipad_Infrared_01.png ipad_Infrared_02.png \
#       --camera approx-camera.json --start iphone-lidar-published -o fit.json
# approx-camera.json: 640 x 480, fx = fy = 385, centred, no distortion (the real
# intrinsics are not published; docs/pattern-calibration.md shows the fit barely
# depends on them). value, 1-sigma from the fit's covariance.
FITTED = {
    "minigrid_step_x": (4.212721, 0.001438),
    "minigrid_step_y": (8.214987, 0.002245),
    # mrad, minigrid order (my, mx) = (-1,-1), (-1,0), (-1,1), (0,-1), ... (1,1)
    "minigrid_turns_mrad": (
        [-12.8343, -8.8919, -4.33, -9.5845, -8.1937, -6.199, -7.6024, -7.0892, -8.0283],
        [0.506, 0.5573, 0.5071, 0.5856, 0.6346, 0.581, 0.5413, 0.5843, 0.5345],
    ),
}
FIT_DATA = [
    {"photo": "ipad_Infrared_01.png", "dots": 576, "rms_px": 0.4769},
    {"photo": "ipad_Infrared_02.png", "dots": 571, "rms_px": 0.4905},
]
FIT_RMS_PX = 0.4838  # both photos, after the fit (per dot, |residual|)
PUBLISHED_RMS_PX = 0.827  # the published model on the same photos, homographies free
# Fitted to each photo alone, the turns differ by up to ~4.5 mrad and the steps by
# ~0.001 pitch: more than the covariance sigmas, which assume independent detection
# noise. Residual structure that depends on the photo (the unknown lens's distortion,
# the floor's flatness) sets the real uncertainty; docs/pattern-calibration.md.
SPREAD_NOTE = (
    "sigma is the fit's covariance (independent detection noise); fitted to each photo "
    "alone the minigrid turns differ by up to ~4.5 mrad, so their real uncertainty is "
    "~2 mrad (docs/pattern-calibration.md)"
)

CANNOT_DETERMINE = (
    "A planar fit (a free homography per photo) cannot determine the pattern's centre "
    "offset (x0, y0) or its angular scale (sphere_scale, and the row pitch dy with it): "
    "they change the rays beyond a homography only to second order, and that trades "
    "against the camera's intrinsics and distortion. They keep the published values "
    "(sigma null)."
)


def _param(value, unit, determined_by, note, sigma=None) -> dict:
    return {
        "value": value,
        "sigma": sigma,
        "unit": unit,
        "determined_by": determined_by,
        "note": note,
    }


def _common_parameters() -> dict:
    p = PUBLISHED
    return {
        "dx": _param(p["dx"], "pitch", "fixed", "column pitch; the unit of the plane coordinates"),
        "dy": _param(
            p["dy"], "dx", "published", "row pitch is 0.5 dy; sets the angular scale in y"
        ),
        "x0": _param(p["x0"], "dx", "published", "pattern centre offset"),
        "y0": _param(p["y0"], "dy", "published", "pattern centre offset"),
        "sphere_scale": _param(
            p["sphere_scale"], "1/pitch", "published", "angular scale: X = s x, Y = s y"
        ),
        "rows": _param(pg.ROWS, "", "fixed", "rows per minigrid; even rows shifted +0.5 dx"),
        "cols": _param(pg.COLS, "", "fixed", "columns per minigrid"),
        "minigrids": _param(list(pg.MINIGRIDS), "", "fixed", "minigrid indices along x and y"),
    }


_TURN_NOTE = (
    "turn of each minigrid about its own centre, positive from +x towards +y; "
    "order (my, mx) = (-1,-1), (-1,0), (-1,1), (0,-1), (0,0), (0,1), (1,-1), (1,0), (1,1)"
)


def published_model() -> dict:
    p = PUBLISHED
    params = _common_parameters()
    params["minigrid_step_x"] = _param(
        p["minigrid_step_x"], "dx", "published", "gap between minigrids: step - 4 dx"
    )
    params["minigrid_step_y"] = _param(
        p["minigrid_step_y"], "dy", "published", "gap between minigrids: step - 8 dy"
    )
    params["minigrid_turns_mrad"] = _param([0.0] * 9, "mrad", "published", _TURN_NOTE)
    geom = pg.geometry_from_parameters(params)
    return pg.build_model_file(
        geom,
        name="iphone-lidar-published",
        description=DESCRIPTION + " Published geometry.",
        provenance={
            "source": "PatternTrack (CHI '25): published reverse-engineered model; approximate",
            "method": "published values, no fit",
            "data_used": [],
            "cannot_determine": "not fitted; about 1.4 mrad RMS off the real pattern",
        },
        parameters=params,
    )


def fitted_model() -> dict:
    params = _common_parameters()
    (sx, ssx), (sy, ssy) = FITTED["minigrid_step_x"], FITTED["minigrid_step_y"]
    turns, sturns = FITTED["minigrid_turns_mrad"]
    params["minigrid_step_x"] = _param(
        sx, "dx", "fit", f"gap between minigrids: step - 4 = {sx - 4:.4f} dx", ssx
    )
    params["minigrid_step_y"] = _param(
        sy, "dy", "fit", f"gap between minigrids: step - 8 = {sy - 8:.4f} dy", ssy
    )
    params["minigrid_turns_mrad"] = _param(list(turns), "mrad", "fit", _TURN_NOTE, list(sturns))
    geom = pg.geometry_from_parameters(params)
    return pg.build_model_file(
        geom,
        name="iphone-lidar",
        description=DESCRIPTION + " Geometry refitted to real photos.",
        provenance={
            "source": "two real IR photos of an iPad Pro's rear LiDAR pattern on a floor "
            "(cggos/cggos.github.io img/post/camera/IR/ipad_Infrared_01.png, _02.png), "
            "starting from the published model",
            "method": "patterntrack calibrate pattern: dots detected and assigned lattice "
            "ids, then least squares over one homography per photo, the two minigrid steps "
            "and nine minigrid turns; sigma from the fit's covariance",
            "data_used": FIT_DATA,
            "rms_px": FIT_RMS_PX,
            "published_model_rms_px": PUBLISHED_RMS_PX,
            "uncertainty": SPREAD_NOTE,
            "cannot_determine": CANNOT_DETERMINE,
        },
        parameters=params,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out-dir", type=Path, default=HERE, help="output folder")
    args = parser.parse_args()
    args.out_dir.mkdir(parents=True, exist_ok=True)
    for model in (fitted_model(), published_model()):
        out = args.out_dir / f"{model['name']}.json"
        out.write_text(json.dumps(model, indent=1) + "\n")
        print(f"wrote {out}: {len(model['lattice'])} lattice dots, {len(model['phases'])} phases")


if __name__ == "__main__":
    main()
