#!/usr/bin/env python3
"""Benchmark of `patterntrack calibrate pattern` (prints figures; no pass/fail).

1. Simulated (figures labelled as such): three IR photos of a simulated emitter's
   pattern on a floor, rendered with the simulator's radiometry and sensor model
   (patterntrack.sim.pattern_photo), the four phases at unequal brightness, the camera's
   true intrinsics slightly distorted; the calibrator gets only approximate
   intrinsics. Model error: RMS angle between the calibrated and the true rays,
   after the best common rotation (an emitter's orientation is not part of a model).
2. Real photos (../shared/data/ir-lidar-pattern): calibrate from one photo, then
   explain the other with only its homography free; the published model likewise.

Usage: .venv/bin/python patterns/bench_calibration.py [--seeds N]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "host-tools"))

import patterntrack as pt  # noqa: E402
from patterntrack import pattern_geometry as pg  # noqa: E402
from patterntrack.camera import Camera  # noqa: E402
from patterntrack.sim.emitter_geometry import real_emitter_rays  # noqa: E402
from patterntrack.sim.pattern_photo import render_pattern_photo  # noqa: E402
from patterntrack_cli.calib.pattern import (  # noqa: E402
    find_pattern,
    fit_pattern,
    homography_residuals,
)

REAL = REPO.parent / "shared" / "data" / "ir-lidar-pattern"
PHASE_BRIGHTNESS = (1.0, 0.7, 0.5, 0.3)  # share of the exposure each phase got

TRUE_CAMERA = Camera(640, 480, 386.0, 386.0, 321.4, 238.2, "pinhole", (-0.01, 0.0))
APPROX_CAMERA = Camera(640, 480, 380.0, 380.0, 319.5, 239.5, "pinhole", ())


def rotation_aligned_rms_mrad(a: np.ndarray, b: np.ndarray) -> float:
    """RMS angle between rays a and b after the best rotation of a onto b (Kabsch)."""
    u, _, vt = np.linalg.svd(a.T @ b)
    d = np.sign(np.linalg.det(u @ vt))
    R = (u @ np.diag([1, 1, d]) @ vt).T
    return pg.angular_rms_mrad(a @ R.T, b)


def simulated(seeds: int, structured: float, random: float) -> None:
    published = pt.PatternModel.builtin("iphone-lidar-published", "all")
    ref = pg.LatticeGeometry().rays()
    f_px = APPROX_CAMERA.fx
    errors, param_errors, start_errors, rms, photos_used = [], [], [], [], []
    for seed in range(seeds):
        rng = np.random.default_rng([seed, 16])
        true_rays = real_emitter_rays(published, rng, structured, random)
        photos = []
        for k in range(3):
            img, _ = render_pattern_photo(true_rays, TRUE_CAMERA, rng, PHASE_BRIGHTNESS)
            got = find_pattern(f"sim{k}", img, APPROX_CAMERA, ref)
            if isinstance(got, str):
                print(f"  seed {seed} photo {k}: {got}")
                continue
            photos.append(got)
        photos_used.append(len(photos))
        if not photos:
            print(f"  seed {seed}: no usable photo")
            continue
        parametric = fit_pattern(photos, pg.LatticeGeometry(), f_px, min_photos_per_dot=10**9)
        param_errors.append(rotation_aligned_rms_mrad(parametric.rays, true_rays))
        fit = fit_pattern(photos, pg.LatticeGeometry(), f_px)
        errors.append(rotation_aligned_rms_mrad(fit.rays, true_rays))
        start_errors.append(rotation_aligned_rms_mrad(ref, true_rays))
        rms.append(fit.rms_px)
        print(
            f"  seed {seed}: {len(photos)} photos, {[len(p.lattice_ids) for p in photos]} dots, "
            f"fit {fit.rms_px:.3f} px; model error {errors[-1]:.3f} mrad "
            f"(parametric only {param_errors[-1]:.3f}) "
            f"(start {start_errors[-1]:.3f}); {fit.corrections_note}"
        )
    print(
        f"SIMULATED emitter {structured} mrad structured + {random} mrad random, 3 photos: "
        f"model error median {np.median(errors):.3f} mrad RMS, parametric only "
        f"{np.median(param_errors):.3f} (start model "
        f"{np.median(start_errors):.3f}), fit residual median {np.median(rms):.3f} px, "
        f"{seeds} seeds, {sum(photos_used)} of {3 * seeds} photos usable"
    )


def real() -> None:
    if not REAL.is_dir():
        print(f"real photos: {REAL} absent, skipped")
        return
    names = ["ipad_Infrared_01.png", "ipad_Infrared_02.png"]
    cam = APPROX_CAMERA
    f_px = cam.fx
    ref = pg.LatticeGeometry().rays()
    photos = {}
    for n in names:
        img = cv2.imread(str(REAL / n), cv2.IMREAD_GRAYSCALE)
        photos[n] = (img, find_pattern(n, img, cam, ref))
    print(
        f"{'calibrated on':<24} {'explains':<24} {'dots':>5} {'fitted px':>10} {'published px':>13}"
    )
    for a in names:
        fit = fit_pattern([photos[a][1]], pg.LatticeGeometry(), f_px)
        for b in names:
            if b == a:
                continue
            img = photos[b][0]
            other = find_pattern(b, img, cam, fit.rays)  # re-detected with the calibrated model
            _, r = homography_residuals(fit.rays, other, f_px)
            _, r0 = homography_residuals(ref, photos[b][1], f_px)
            print(
                f"{a:<24} {b:<24} {len(other.lattice_ids):>5} "
                f"{np.sqrt((r**2).sum(1).mean()):10.3f} {np.sqrt((r0**2).sum(1).mean()):13.3f}"
            )
    both = fit_pattern([photos[n][1] for n in names], pg.LatticeGeometry(), f_px)
    print(
        f"both photos jointly: {both.rms_px:.3f} px, {both.rms_mrad:.3f} mrad RMS; model moved "
        f"{pg.angular_rms_mrad(both.rays, ref):.3f} mrad RMS from the published one"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    args = ap.parse_args()
    t = time.time()
    real()
    for structured, random in ((1.5, 0.0), (1.5, 0.5)):
        simulated(args.seeds, structured, random)
    print(f"({time.time() - t:.0f} s)")


if __name__ == "__main__":
    main()
