"""`patterntrack calibrate`: camera intrinsics, the IR-to-phone camera extrinsic, and
the LiDAR dot-pattern model."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from patterntrack.camera import Camera, CameraError

from . import calibrate_pattern, pairing_store
from .calib import board as boards
from .calib.extrinsics import calibrate_stereo
from .calib.intrinsics import MODELS, CalibrationError, calibrate
from .cli import CommandError
from .progress import Progress


def _board_arg(text: str) -> tuple[int, int]:
    try:
        cols, rows = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise CommandError(
            f"--board {text!r}: give the inner corners as COLSxROWS, e.g. 8x6 for a board "
            "of 9 x 7 squares"
        ) from None
    if cols < 3 or rows < 3 or cols == rows:
        raise CommandError(
            f"--board {text}: need at least 3x3 inner corners and COLS != ROWS "
            "(a square grid has no unique orientation)"
        )
    return cols, rows


def _size_arg(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
        if w <= 0 or h <= 0:
            raise ValueError
    except ValueError:
        raise CommandError(f"--scale-to {text!r}: give WIDTHxHEIGHT, e.g. 640x360") from None
    return w, h


def register(sub) -> None:
    p = sub.add_parser(
        "calibrate",
        help="calibrate the IR camera (intrinsics), IR-to-phone extrinsic or the dot pattern",
        description="Camera calibration from checkerboard photos; pattern-model "
        "calibration from photos of the projected dots.",
    )
    csub = p.add_subparsers(dest="what", metavar="WHAT", required=True)

    pi = csub.add_parser(
        "intrinsics",
        help="estimate the IR camera model from checkerboard photos and write camera.json",
        description="Estimate the camera model (pinhole with radial/tangential distortion, "
        "or fisheye) from photos of a checkerboard; report each photo's reprojection "
        "error, drop outliers and write camera.json.",
    )
    pi.add_argument(
        "photos", nargs="+", type=Path, help="photo files or folders of photos (JPEG, PNG, ...)"
    )
    pi.add_argument(
        "--board",
        default="8x6",
        help="inner corners COLSxROWS (a board of 9x7 squares has 8x6); default 8x6",
    )
    pi.add_argument(
        "--square",
        type=float,
        default=0.025,
        help="square size in metres (does not change the intrinsics; sets the board "
        "distances printed); default 0.025",
    )
    pi.add_argument(
        "--model",
        choices=[*MODELS, "auto"],
        default="pinhole",
        help="lens model: pinhole (k1 k2 p1 p2 k3), fisheye (k1..k4), or auto "
        "(fit both, keep the lower RMS); default pinhole",
    )
    pi.add_argument(
        "-o", "--out", type=Path, default=Path("camera.json"), help="output file (camera.json)"
    )
    pi.add_argument(
        "--scale-to",
        metavar="WxH",
        help="also rescale the result to the camera mode the module streams in, e.g. "
        "640x360 when the photos were upscaled to 1440x810",
    )
    pi.add_argument(
        "--min-photos", type=int, default=4, help="refuse with fewer usable photos (default 4)"
    )
    pi.add_argument(
        "--outlier-factor",
        type=float,
        default=2.5,
        help="drop a photo whose RMS exceeds this times the median (and 0.5 px); default 2.5",
    )
    pi.add_argument(
        "--module",
        metavar="ID",
        help="also store the camera model in this paired module's pairing record",
    )
    pi.set_defaults(func=run_intrinsics)

    pe = csub.add_parser(
        "extrinsics",
        help="estimate the IR camera's pose in the phone camera frame (T_phone_ir)",
        description="From photos of one checkerboard taken at the same moment by the "
        "module's IR camera and the phone's RGB camera, estimate T_phone_ir with a full "
        "stereo calibration. Photos are paired by file name (stem) or, when the names "
        "differ, by sorted order.",
    )
    pe.add_argument("--ir", type=Path, required=True, help="folder of IR camera photos")
    pe.add_argument("--phone", type=Path, required=True, help="folder of phone camera photos")
    pe.add_argument(
        "--ir-camera",
        type=Path,
        required=True,
        help="IR camera intrinsics (camera.json from `calibrate intrinsics`)",
    )
    pe.add_argument(
        "--phone-camera",
        type=Path,
        required=True,
        help="phone camera intrinsics as camera.json (from the phone's AR framework or "
        "`calibrate intrinsics` on phone photos)",
    )
    pe.add_argument("--board", default="8x6", help="inner corners COLSxROWS; default 8x6")
    pe.add_argument(
        "--square",
        type=float,
        required=True,
        help="measured square size in metres (sets the scale of the translation)",
    )
    pe.add_argument("--min-pairs", type=int, default=3, help="refuse with fewer usable pairs")
    pe.add_argument(
        "--module", metavar="ID", help="store T_phone_ir in this paired module's pairing record"
    )
    pe.add_argument("-o", "--out", type=Path, help="also write T_phone_ir as JSON to this file")
    pe.set_defaults(func=run_extrinsics)
    calibrate_pattern.register(csub)


def _collect(paths: list[Path]) -> list[Path]:
    files: list[Path] = []
    for p in paths:
        if not p.exists():
            raise CommandError(f"{p}: no such file or folder")
        got = boards.list_images(p)
        if p.is_dir() and not got:
            raise CommandError(f"{p}: no photos (looked for {', '.join(boards.IMAGE_SUFFIXES)})")
        files += got
    return files


def _detect_all(files: list[Path], board: boards.Board, label: str) -> list[boards.Detection]:
    out = []
    with Progress(len(files), label) as bar:
        for f in files:
            out.append(boards.detect(f, board))
            bar.step(note=f.name)
    return out


def _load_camera(path: Path, what: str) -> Camera:
    try:
        return Camera.load(path)
    except CameraError as e:
        raise CommandError(f"{what}: {e}; write it with `patterntrack calibrate intrinsics`") from e


def run_intrinsics(args) -> int:
    cols, rows = _board_arg(args.board)
    if not args.square > 0:
        raise CommandError("--square must be a positive length in metres")
    if args.min_photos < 3:
        raise CommandError("--min-photos must be at least 3")
    board = boards.Board(cols, rows, args.square)
    files = _collect(args.photos)
    dets = _detect_all(files, board, "finding the board")
    models = list(MODELS) if args.model == "auto" else [args.model]
    results, errors = [], []
    for m in models:
        try:
            results.append(calibrate(dets, board, m, args.min_photos, args.outlier_factor))
        except CalibrationError as e:
            errors.append(f"{m}: {e}")
    if not results:
        raise CommandError("; ".join(errors))
    res = min(results, key=lambda r: r.rms)
    cam = res.camera
    print(f"{'photo':<28} {'RMS px':>8}")
    for d in dets:
        name = d.path.name
        if name in res.per_image:
            print(f"{name:<28} {res.per_image[name]:8.3f}")
        else:
            print(f"{name:<28} {'dropped':>8}  {res.dropped.get(name, '')}")
    if len(results) > 1:
        for r in results:
            print(f"model {r.camera.model}: RMS {r.rms:.3f} px")
    print(
        f"{cam.model} {cam.width}x{cam.height}: fx {cam.fx:.2f} fy {cam.fy:.2f} "
        f"cx {cam.cx:.2f} cy {cam.cy:.2f} dist [{', '.join(f'{v:.5f}' for v in cam.dist)}]"
    )
    if res.std is not None:
        sfx, sfy, scx, scy = res.std
        print(f"1-sigma: fx {sfx:.2f} fy {sfy:.2f} cx {scx:.2f} cy {scy:.2f} px")
        if max(scx / cam.width, scy / cam.height) > 0.01:
            print(
                "warning: the principal point is poorly constrained; add photos with the "
                "board near every image corner and tilted towards and away from the camera"
            )
    print(f"overall RMS {res.rms:.3f} px over {len(res.per_image)} of {len(dets)} photos")
    if res.rms > 2.0:
        print(
            "warning: RMS above 2 px; sharper photos with the board filling more of the "
            "view and reaching the image corners give a better model"
        )
    out = res.camera_json()
    if args.scale_to:
        w, h = _size_arg(args.scale_to)
        scaled = cam.scaled(w, h)
        extra = out.pop("calibration")
        out = scaled.to_dict()
        extra["from_size"] = [cam.width, cam.height]
        out["calibration"] = extra
        print(
            f"rescaled to {w}x{h}: fx {scaled.fx:.2f} fy {scaled.fy:.2f} "
            f"cx {scaled.cx:.2f} cy {scaled.cy:.2f}"
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {args.out}")
    if args.module:
        try:
            rec = pairing_store.load(args.module)
            stored = _at_module_size(out, rec)
            path = pairing_store.update(args.module, camera=stored)
        except pairing_store.PairingStoreError as e:
            raise CommandError(str(e)) from e
        print(f"stored the camera model in {path}")
    return 0


def _at_module_size(model: dict, rec: dict) -> dict:
    """The model at the size the paired module streams (from its device info at
    pairing): rescaled when that is a pure resize of the photos, refused otherwise."""
    from .camera_mode import CameraModeError, describe_rescale, fit_to_mode

    size = (rec.get("device") or {}).get("size")
    if not size:
        return model
    cam = Camera.from_dict(model, "the calibration")
    try:
        fitted = fit_to_mode(cam, int(size[0]), int(size[1]), "the calibration")
    except CameraModeError as e:
        raise CommandError(f"{e}; the pairing was not changed") from None
    if fitted is not cam:
        print(f"note: for module {rec['module_id']}: {describe_rescale(cam, fitted, 'the model')}")
    return fitted.to_dict()


def _pair_photos(ir: list[Path], phone: list[Path]) -> list[tuple[str, Path, Path]]:
    by_stem = {p.stem: p for p in phone}
    common = [p for p in ir if p.stem in by_stem]
    if common:
        return [(p.stem, p, by_stem[p.stem]) for p in common]
    if len(ir) != len(phone):
        raise CommandError(
            f"{len(ir)} IR photos and {len(phone)} phone photos with no file names in "
            "common: name each pair alike (ir/003.png with phone/003.jpg) or give equal counts"
        )
    return [(f"{a.stem}+{b.stem}", a, b) for a, b in zip(ir, phone)]


def run_extrinsics(args) -> int:
    cols, rows = _board_arg(args.board)
    if not args.square > 0:
        raise CommandError("--square must be the measured square size in metres (> 0)")
    if args.min_pairs < 2:
        raise CommandError("--min-pairs must be at least 2")
    board = boards.Board(cols, rows, args.square)
    ir_cam = _load_camera(args.ir_camera, "--ir-camera")
    ph_cam = _load_camera(args.phone_camera, "--phone-camera")
    if args.module:
        try:
            pairing_store.load(args.module)  # fail before the long work
        except pairing_store.PairingStoreError as e:
            raise CommandError(str(e)) from e
    pairs = _pair_photos(_collect([args.ir]), _collect([args.phone]))
    ir_det = _detect_all([p[1] for p in pairs], board, "IR photos")
    ph_det = _detect_all([p[2] for p in pairs], board, "phone photos")
    for cam, dets, what in ((ir_cam, ir_det, "IR"), (ph_cam, ph_det, "phone")):
        for d in dets:
            if d.corners is not None and d.size != (cam.width, cam.height):
                raise CommandError(
                    f"{d.path}: {d.size[0]}x{d.size[1]} photo but the {what} camera.json is "
                    f"{cam.width}x{cam.height}: use the camera.json of this camera mode"
                )
    try:
        ext = calibrate_stereo(
            [(n, a, b) for (n, _, _), a, b in zip(pairs, ir_det, ph_det)],
            board,
            ir_cam,
            ph_cam,
            args.min_pairs,
        )
    except CalibrationError as e:
        raise CommandError(str(e)) from e
    for name, _, _ in pairs:
        if name in ext.per_pair:
            print(f"{name:<28} {ext.per_pair[name]:8.3f} px")
        else:
            print(f"{name:<28} {'dropped':>8}  {ext.dropped.get(name, '')}")
    angle = float(np.degrees(np.arccos(np.clip((np.trace(ext.R) - 1) / 2, -1, 1))))
    t = ext.t
    print(
        f"T_phone_ir: t = [{t[0]:.4f}, {t[1]:.4f}, {t[2]:.4f}] m "
        f"(|t| {np.linalg.norm(t) * 1000:.1f} mm), rotation {angle:.2f} deg"
    )
    print(f"overall RMS {ext.rms_px:.3f} px over {len(ext.per_pair)} of {len(pairs)} pairs")
    out = ext.as_json()
    if args.out:
        args.out.write_text(json.dumps({"T_phone_ir": out}, indent=2) + "\n")
        print(f"wrote {args.out}")
    if args.module:
        try:
            path = pairing_store.update(args.module, T_phone_ir=out)
        except pairing_store.PairingStoreError as e:
            raise CommandError(str(e)) from e
        print(f"stored T_phone_ir in {path}")
    if not args.out and not args.module:
        print("note: nothing stored; pass --module ID or --out FILE to keep the result")
    return 0
