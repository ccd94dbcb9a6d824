"""`patterntrack simulate`: write a simulated capture folder with truth."""

from __future__ import annotations

import time
from pathlib import Path

from .cli import CommandError, UsageError


def register(sub) -> None:
    p = sub.add_parser(
        "simulate",
        help="write a simulated capture folder (IR frames, depth, plane, truth)",
        usage="patterntrack simulate -o DIR [options]\n       patterntrack simulate --list-scenes",
        description=(
            "Simulate the module's IR camera watching a peer's LiDAR dot pattern and "
            "write a capture folder (camera.json, frames/NNNNNN.png, .depth.png, "
            ".plane.json, .json with metadata and truth). Deterministic by --seed."
        ),
    )
    p.add_argument(
        "--scene",
        default="table",
        help="table | wall | study:<surface>:<angle>:<distance>, e.g. "
        "study:concrete-sidewalk:30:1.5 (default: table); --list-scenes lists them",
    )
    p.add_argument("--frames", type=int, default=30, help="number of frames (default 30)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument(
        "-o", "--out", type=Path, metavar="DIR", help="capture folder to write (required)"
    )
    p.add_argument("--overwrite", action="store_true", help="replace frames in --out")
    p.add_argument("--no-noise", action="store_true", help="no shot/read noise, no depth noise")
    p.add_argument("--no-ambient", action="store_true", help="no ambient IR")
    p.add_argument("--no-depth", action="store_true", help="do not write depth maps")
    p.add_argument(
        "--partial", action="store_true", help="the pulse falls across the rolling-shutter readout"
    )
    p.add_argument(
        "--collision", action="store_true", help="a second peer projects in the same slot"
    )
    p.add_argument(
        "--own-pattern", action="store_true", help="the viewer phone's own LiDAR is visible too"
    )
    p.add_argument("--occluder", action="store_true", help="a cup on the surface and a hand")
    p.add_argument("--outliers", action="store_true", help="stray reflections (bright spots)")
    p.add_argument(
        "--distortion",
        choices=["none", "radial", "fisheye"],
        default="none",
        help="lens model of the simulated IR camera (default none: ideal pinhole)",
    )
    p.add_argument("--bits", type=int, choices=[8, 16], default=8, help="frame bit depth")
    p.add_argument("--focus-m", type=float, help="lens focus distance in metres: adds defocus blur")
    p.add_argument(
        "--model-error-mrad",
        type=float,
        default=0.0,
        help="rms error of the real emitters' dot directions against the pattern model (mrad)",
    )
    p.add_argument("--list-scenes", action="store_true", help="print the scene names and exit")
    p.set_defaults(func=run)


def run(args) -> int:
    from patterntrack.capture import CaptureError, CaptureWriter
    from patterntrack.sim import scenes

    if args.list_scenes:
        print("\n".join(scenes.scene_names()))
        return 0
    if args.out is None:
        raise UsageError("-o/--out DIR is required: the capture folder to write")
    if args.frames < 1:
        raise UsageError(f"--frames must be >= 1, got {args.frames}")
    try:
        scene = scenes.scene_by_name(args.scene)
        opts = scenes.SceneOptions(
            noise=not args.no_noise,
            ambient=not args.no_ambient,
            depth=not args.no_depth,
            partial=args.partial,
            collision=args.collision,
            own_pattern=args.own_pattern,
            occluder=args.occluder,
            outliers=args.outliers,
            distortion=args.distortion,
            bits=args.bits,
            model_error_rad=args.model_error_mrad * 1e-3,
            focus_m=args.focus_m,
        )
        writer = CaptureWriter(args.out, opts.camera(), overwrite=args.overwrite)
    except (ValueError, CaptureError) as e:
        raise CommandError(str(e)) from None
    t0 = time.monotonic()
    dots = 0
    for fr in scenes.simulate(scene, args.frames, args.seed, opts):
        writer.write(fr.index, fr.image, fr.depth_mm, fr.plane, fr.meta)
        dots += len(fr.meta["truth"]["peers"][0]["dots"]["ids"])
    dt = time.monotonic() - t0
    print(
        f"wrote {writer.count} frames of scene {scene.name} (seed {args.seed}) to {args.out} "
        f"in {dt:.1f} s; mean {dots / writer.count:.1f} visible peer dots per frame"
    )
    return 0
