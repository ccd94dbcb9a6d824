"""`patterntrack calibrate pattern`: fit the LiDAR dot-pattern model to photos."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import patterntrack as pt
from patterntrack import pattern_geometry as pg
from patterntrack.camera import Camera, CameraError
from patterntrack.capture import Capture, CaptureError

from .calib import board as boards
from .calib.pattern import (
    PatternFitError,
    find_pattern,
    fit_pattern,
    homography_residuals,
    model_file,
)
from .calib.pattern_plot import write_residual_plot
from .cli import CommandError
from .progress import Progress


def register(csub) -> None:
    pp = csub.add_parser(
        "pattern",
        help="fit the LiDAR dot-pattern model to photos of the pattern on a flat surface",
        description="Fit the dot-pattern model (the two minigrid gap sizes, a turn of every "
        "minigrid, and per-dot ray corrections where enough photos see a dot) to photos of "
        "the projected pattern on a flat surface, with any of its four phases visible. Each "
        "photo gets its own homography, so the surface's pose and the camera's focal length "
        "need not be known; the camera model mainly removes lens distortion and converts "
        "residuals to mrad. Photos without a usable pattern are named and skipped.",
    )
    pp.add_argument(
        "photos",
        nargs="+",
        type=Path,
        help="photos (PNG, JPEG, ...), folders of photos, or capture folders",
    )
    pp.add_argument("--camera", type=Path, required=True, help="camera.json of the photos")
    pp.add_argument("-o", "--out", type=Path, required=True, help="pattern model file to write")
    pp.add_argument(
        "--start",
        default="iphone-lidar-published",
        help="model to start from: a built-in name or a pattern file; default "
        "iphone-lidar-published",
    )
    pp.add_argument("--name", help="name of the written model; default: the file's stem")
    pp.add_argument(
        "--min-dots", type=int, default=60, help="skip photos with fewer matched dots; default 60"
    )
    pp.add_argument(
        "--max-rms-px",
        type=float,
        default=2.0,
        help="skip photos a homography of the starting model explains worse than this "
        "(not a flat surface); default 2.0",
    )
    pp.add_argument(
        "--min-photos-per-dot",
        type=int,
        default=3,
        help="per-dot corrections only for dots seen in at least this many photos; default 3",
    )
    pp.add_argument("--no-corrections", action="store_true", help="fit the parametric model only")
    pp.add_argument(
        "--plot", type=Path, help="residual plot PNG; default <out stem>-residuals.png beside -o"
    )
    pp.set_defaults(func=run_pattern)


def _start_model(spec: str) -> tuple[dict, Path]:
    path = Path(spec)
    if not path.suffix == ".json":
        if spec not in pt.builtin_patterns():
            raise CommandError(
                f"--start {spec!r}: no such file or built-in model "
                f"(built-in: {', '.join(pt.builtin_patterns())})"
            )
        path = pt.data_path(f"{spec}.json")
    try:
        start = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise CommandError(f"--start {spec}: cannot read the model: {e}") from e
    need = ("minigrid_step_x", "minigrid_step_y", "minigrid_turns_mrad", "sphere_scale")
    if start.get("format") != pg.FORMAT or not all(k in start.get("parameters", {}) for k in need):
        raise CommandError(
            f"--start {spec}: not a parametric {pg.FORMAT} model (needs parameters "
            f"{', '.join(need)})"
        )
    return start, path


def _images(paths: list[Path]):
    """(name, grey image or None, reason) for every photo or capture frame."""
    for p in paths:
        if not p.exists():
            raise CommandError(f"{p}: no such file or folder")
        if p.is_dir() and (p / "frames").is_dir():
            try:
                cap = Capture(p)
                for fr in cap:
                    yield f"{p.name}/frames/{fr.index:06d}", fr.image, ""
            except CaptureError as e:
                yield str(p), None, f"capture folder unreadable: {e}"
            continue
        files = boards.list_images(p)
        if p.is_dir() and not files:
            raise CommandError(f"{p}: no photos (looked for {', '.join(boards.IMAGE_SUFFIXES)})")
        for f in files:
            img = cv2.imread(str(f), cv2.IMREAD_ANYCOLOR | cv2.IMREAD_ANYDEPTH)
            if img is None:
                yield f.name, None, "not a readable image"
            else:
                yield f.name, boards.to_gray(img), ""


def run_pattern(args) -> int:
    try:
        camera = Camera.load(args.camera)
    except CameraError as e:
        raise CommandError(f"--camera: {e}") from e
    start, start_path = _start_model(args.start)
    base = pg.geometry_from_parameters(start["parameters"])
    ref = base.rays()
    f_px = 0.5 * (camera.fx + camera.fy)
    found, skipped = [], []
    items = list(_images(args.photos))
    with Progress(len(items), "finding the pattern") as bar:
        for name, img, reason in items:
            got = reason or find_pattern(name, img, camera, ref, args.min_dots, args.max_rms_px)
            if isinstance(got, str):
                skipped.append((name, got))
            else:
                found.append(got)
            bar.step(note=name)
    for name, why in skipped:
        print(f"skipped {name}: {why}")
    if not found:
        raise CommandError(
            f"no usable photo among {len(items)}: none shows enough of the pattern on a flat "
            "surface (see the reasons above)"
        )
    min_per_dot = 10**9 if args.no_corrections else args.min_photos_per_dot
    try:
        fit = fit_pattern(found, base, f_px, min_photos_per_dot=min_per_dot)
    except PatternFitError as e:
        raise CommandError(str(e)) from e
    start_rms = np.sqrt(
        np.mean(
            np.concatenate(
                [(homography_residuals(ref, p, f_px)[1] ** 2).sum(axis=1) for p in fit.photos]
            )
        )
    )
    print(f"{'photo':<32} {'dots':>5} {'RMS px':>7} {'RMS mrad':>9} {'outliers':>8}")
    for ph, rm in zip(fit.photos, fit.residual_mrad):
        mr = float(np.sqrt((rm**2).sum(axis=1).mean()))
        print(
            f"{ph.name:<32} {len(ph.lattice_ids):>5} {fit.per_photo_px[ph.name]:7.3f} "
            f"{mr:9.3f} {fit.dropped_dots[ph.name]:>8}"
        )
    g, s = fit.geometry, fit.sigma
    print(f"{'parameter':<22} {'value':>10} {'1-sigma':>9}  unit")
    print(
        f"{'minigrid_step_x':<22} {g.step_x:10.5f} {s['step_x']:9.5f}  dx (gap {g.step_x - 4:.4f})"
    )
    print(
        f"{'minigrid_step_y':<22} {g.step_y:10.5f} {s['step_y']:9.5f}  dy (gap {g.step_y - 8:.4f})"
    )
    for k, (t, st) in enumerate(zip(g.turns_rad, s["turns_rad"])):
        my, mx = divmod(k, 3)
        label = f"turn minigrid ({mx - 1:+d},{my - 1:+d})"
        print(f"{label:<22} {t * 1e3:10.4f} {st * 1e3:9.4f}  mrad")
    print("not determined by a planar fit (kept from the start model): x0, y0, sphere_scale, dy")
    print(fit.corrections_note)
    print(
        f"overall RMS {fit.rms_px:.3f} px, {fit.rms_mrad:.3f} mrad over {len(fit.photos)} "
        f"photo(s), {sum(len(p.lattice_ids) for p in fit.photos)} dots (parametric "
        f"{fit.parametric_rms_px:.3f} px; the start model {start['name']!r} leaves "
        f"{start_rms:.3f} px)"
    )
    name = args.name or args.out.stem
    cam_note = (
        f"{args.camera.name}: {camera.model} {camera.width}x{camera.height}, fx {camera.fx:.1f} "
        f"fy {camera.fy:.1f}"
    )
    out = model_file(fit, start, name, cam_note)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    try:
        pt.PatternModel.from_file(str(args.out), "all")
    except pt.PatternModelError as e:  # a bug, not the user's fault: say so loudly
        raise CommandError(f"the written model does not load: {e}") from e
    plot = args.plot or args.out.with_name(args.out.stem + "-residuals.png")
    write_residual_plot(
        plot,
        fit,
        camera.width,
        camera.height,
        f"{name}: residuals after the fit (start {start_path.name})",
    )
    print(f"wrote {args.out} and {plot}")
    return 0
