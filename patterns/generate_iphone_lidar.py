#!/usr/bin/env python3
"""Writes patterns/iphone-lidar.json, the dot-pattern model of Apple's rear LiDAR.

The numbers are the published estimates (PatternTrack, CHI '25; see docs/pattern.md).
Every figure lives in PARAMETERS below and is copied into the output file, so a
refined model is a new data file, not a code change.

Geometry, in "pitch units" on an image plane in front of the emitter:
  x = (x0 + step_x * mx + c + 0.5 * [r even]) * dx
  y = (y0 + step_y * my + 0.5 * r) * dy
then the orthographic sphere map X = s x, Y = s y, Z = sqrt(1 - X^2 - Y^2) gives
the unit ray (X, Y, Z) in the emitter frame (x right, y down, z forward).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

PARAMETERS = {
    "dx": 1.0,  # column pitch
    "dy": 0.62,  # row pitch is 0.5 * dy
    "x0": -1.65,  # pattern centre offset, in dx
    "y0": -4.0,  # pattern centre offset, in dy
    "minigrid_step_x": 4.26,  # minigrid to minigrid, in dx
    "minigrid_step_y": 8.3,  # minigrid to minigrid, in dy
    "minigrids": [-1, 0, 1],  # minigrid indices along x and along y
    "rows": 16,  # rows per minigrid, pitch 0.5 dy, even rows shifted +0.5 dx
    "cols": 4,  # columns per minigrid
    "sphere_scale": 0.0635,  # pitch unit to unit-sphere coordinate
}

# The emission phase the pose pipeline uses: four rows of every minigrid, making
# a regular 4 x 4 grid per minigrid (144 dots, 81 unit squares).
PHASE_ROWS = [2, 6, 10, 14]


def plane_point(mx: int, my: int, r: int, c: int) -> tuple[float, float]:
    p = PARAMETERS
    x = (p["x0"] + p["minigrid_step_x"] * mx + c + (0.5 if r % 2 == 0 else 0.0)) * p["dx"]
    y = (p["y0"] + p["minigrid_step_y"] * my + 0.5 * r) * p["dy"]
    return x, y


def unit_ray(x: float, y: float) -> list[float]:
    s = PARAMETERS["sphere_scale"]
    X, Y = s * x, s * y
    Z = math.sqrt(1.0 - X * X - Y * Y)
    return [X, Y, Z]


def build_model() -> dict:
    p = PARAMETERS
    lattice = []
    index = {}
    for my in p["minigrids"]:
        for mx in p["minigrids"]:
            for r in range(p["rows"]):
                for c in range(p["cols"]):
                    x, y = plane_point(mx, my, r, c)
                    index[(mx, my, r, c)] = len(lattice)
                    lattice.append(
                        {
                            "id": len(lattice),
                            "minigrid": [mx, my],
                            "row": r,
                            "col": c,
                            "plane": [round(x, 12), round(y, 12)],
                            "ray": [round(v, 15) for v in unit_ray(x, y)],
                        }
                    )

    phase_ids = [
        index[(mx, my, r, c)]
        for my in p["minigrids"]
        for mx in p["minigrids"]
        for r in PHASE_ROWS
        for c in range(p["cols"])
    ]
    phase_pos = {lattice_id: k for k, lattice_id in enumerate(phase_ids)}
    squares = []
    for my in p["minigrids"]:
        for mx in p["minigrids"]:
            for i in range(len(PHASE_ROWS) - 1):
                for c in range(p["cols"] - 1):
                    top, bottom = PHASE_ROWS[i], PHASE_ROWS[i + 1]
                    corners = [
                        (mx, my, top, c),
                        (mx, my, top, c + 1),
                        (mx, my, bottom, c + 1),
                        (mx, my, bottom, c),
                    ]
                    squares.append([phase_pos[index[k]] for k in corners])

    return {
        "format": "patterntrack-pattern/1",
        "name": "iphone-lidar",
        "description": "Apple rear LiDAR (iPhone 12 Pro and later Pro, iPad Pro): 940 nm, 576-dot "
        "lattice of nine 4 x 16 minigrids, shown in four phases of 144 dots.",
        "source": "PatternTrack (CHI '25) published reverse-engineered model; approximate",
        "frame": "emitter frame: x right, y down, z forward; rays are unit vectors",
        "parameters": {**p, "phase_rows": PHASE_ROWS},
        "lattice": lattice,
        "phases": [
            {
                "name": "rows-2-6-10-14",
                "lattice_ids": phase_ids,
                "grid_shape": [4, 4],
                "squares_winding": "top-left, top-right, bottom-right, bottom-left "
                "(clockwise as seen from the emitter, x right, y down)",
                "squares": squares,
            }
        ],
        "default_phase": "rows-2-6-10-14",
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out",
        type=Path,
        default=Path(__file__).with_name("iphone-lidar.json"),
        help="output file",
    )
    args = parser.parse_args()
    model = build_model()
    args.out.write_text(json.dumps(model, indent=1) + "\n")
    print(
        f"wrote {args.out}: {len(model['lattice'])} lattice dots, "
        f"{len(model['phases'][0]['lattice_ids'])} phase dots, "
        f"{len(model['phases'][0]['squares'])} squares"
    )


if __name__ == "__main__":
    main()
