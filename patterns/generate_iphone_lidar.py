#!/usr/bin/env python3
"""Writes patterns/iphone-lidar.json, the dot-pattern model of Apple's rear LiDAR.

The numbers are the published estimates (PatternTrack, CHI '25; see PATTERN.md in
the design docs). Every figure lives in PARAMETERS below and is copied into the
output file, so a refined model is a new data file, not a code change.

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

# The emitter shows its lattice in four phases, one group of rows r mod 4 of every
# minigrid each (144 dots, a regular 4 x 4 grid per minigrid, 81 unit squares).
PHASE_COUNT = 4
# The phase the published pipeline uses, the default of from_file().
DEFAULT_PHASE_ROWS = [2, 6, 10, 14]


def phase_name(rows: list[int]) -> str:
    return "rows-" + "-".join(str(r) for r in rows)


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


SQUARES_WINDING = (
    "top-left, top-right, bottom-right, bottom-left (clockwise as seen from the emitter, "
    "x right, y down)"
)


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
                            "phase": r % PHASE_COUNT,
                            "plane": [round(x, 12), round(y, 12)],
                            "ray": [round(v, 15) for v in unit_ray(x, y)],
                        }
                    )

    phases = []
    all_squares = []
    for k in range(PHASE_COUNT):
        rows = list(range(k, p["rows"], PHASE_COUNT))
        phase_ids = [
            index[(mx, my, r, c)]
            for my in p["minigrids"]
            for mx in p["minigrids"]
            for r in rows
            for c in range(p["cols"])
        ]
        phase_pos = {lattice_id: i for i, lattice_id in enumerate(phase_ids)}
        squares = []
        for my in p["minigrids"]:
            for mx in p["minigrids"]:
                for i in range(len(rows) - 1):
                    for c in range(p["cols"] - 1):
                        top, bottom = rows[i], rows[i + 1]
                        corners = [
                            (mx, my, top, c),
                            (mx, my, top, c + 1),
                            (mx, my, bottom, c + 1),
                            (mx, my, bottom, c),
                        ]
                        squares.append([phase_pos[index[key]] for key in corners])
                        all_squares.append([index[key] for key in corners])
        phases.append(
            {
                "name": phase_name(rows),
                "index": k,
                "rows": rows,
                "lattice_ids": phase_ids,
                "grid_shape": [4, 4],
                "squares_winding": SQUARES_WINDING,
                "squares": squares,
            }
        )
    # The whole lattice (a capture that integrates all four phases): lattice order, so
    # squares index the lattice directly.
    phases.append(
        {
            "name": "all",
            "index": None,
            "lattice_ids": list(range(len(lattice))),
            "squares_winding": SQUARES_WINDING,
            "squares": all_squares,
        }
    )
    return {
        "format": "patterntrack-pattern/2",
        "name": "iphone-lidar",
        "description": "Apple rear LiDAR (iPhone 12 Pro and later Pro, iPad Pro): 940 nm, 576-dot "
        "lattice of nine 4 x 16 minigrids, shown in four phases of 144 dots.",
        "source": "PatternTrack (CHI '25) published reverse-engineered model; approximate",
        "frame": "emitter frame: x right, y down, z forward; rays are unit vectors",
        "parameters": {**p, "phase_count": PHASE_COUNT},
        "lattice": lattice,
        "phases": phases,
        "default_phase": phase_name(DEFAULT_PHASE_ROWS),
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
        f"{len(model['phases']) - 1} phases of {len(model['phases'][0]['lattice_ids'])} dots "
        f"and {len(model['phases'][0]['squares'])} squares each"
    )


if __name__ == "__main__":
    main()
