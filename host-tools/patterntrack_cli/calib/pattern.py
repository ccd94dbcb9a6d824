"""Fit the LiDAR pattern model to photos of the pattern on a flat surface.

Unknowns: one homography per photo (tangent-plane coordinates of the emitter's rays
-> undistorted normalised image coordinates; it absorbs the surface's pose, the
emitter's pose and the camera's focal length and principal point) and the global
lattice parameters: the two minigrid steps (gap sizes) and a turn of every minigrid
about its own centre. Residuals are in pixels (normalised units times the focal
length). Uncertainties: the fit's covariance, (J^T J)^-1 times the residual variance.

What a planar fit cannot determine: the pattern's centre offset (x0, y0) and its
angular scale (sphere_scale, and dy with it) change the rays only to second order
beyond what a homography absorbs, and that second order trades against the camera's
intrinsics and lens distortion, which are known only approximately. They keep the
starting model's (published) values.

Per-dot corrections, after the global fit: a dot observed in at least
`min_photos_per_dot` photos gets the ray correction (mrad, in its tangent basis) that
best explains its residuals over those photos, with the homographies refitted; they
are kept only when they lower the residual by more than the detection noise would
(a chi-square test), otherwise the model stays parametric.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from patterntrack import pattern_geometry as pg

from .pattern_dots import apply_homography, assign_lattice, detect_dots, fit_homography

__all__ = [
    "PhotoData",
    "PatternFit",
    "PatternFitError",
    "find_pattern",
    "fit_pattern",
    "homography_residuals",
]


class PatternFitError(ValueError):
    """The photos do not support a fit (message says why)."""


@dataclass
class _Solution:
    x: np.ndarray
    fun: np.ndarray
    jac: np.ndarray


def _jacobian(fun, x: np.ndarray, f0: np.ndarray) -> np.ndarray:
    J = np.empty((f0.size, x.size))
    for j in range(x.size):
        h = 1e-6 * (1.0 + abs(x[j]))
        xp = x.copy()
        xp[j] += h
        J[:, j] = (fun(xp) - f0) / h
    return J


def least_squares(fun, x0: np.ndarray, iterations: int = 50) -> _Solution:
    """Levenberg-Marquardt (Marquardt's diagonal scaling, forward-difference Jacobian)."""
    x = np.asarray(x0, dtype=np.float64).copy()
    f = fun(x)
    cost = float(f @ f)
    lam = 1e-3
    J = _jacobian(fun, x, f)
    for _ in range(iterations):
        A = J.T @ J
        g = J.T @ f
        D = np.diag(np.maximum(np.diag(A), 1e-12))
        improved = False
        for _ in range(10):
            try:
                step = -np.linalg.solve(A + lam * D, g)
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            fn = fun(x + step)
            cn = float(fn @ fn)
            if np.isfinite(cn) and cn < cost:
                done = cost - cn < 1e-12 * max(cost, 1e-30)
                x, f, cost = x + step, fn, cn
                lam = max(lam / 10, 1e-12)
                improved = True
                break
            lam *= 10
        if not improved or done:
            break
        J = _jacobian(fun, x, f)
    return _Solution(x, f, _jacobian(fun, x, f))


@dataclass
class PhotoData:
    """One usable photo: its matched dots (lattice ids, undistorted normalised coords)."""

    name: str
    lattice_ids: np.ndarray  # (M,)
    norm: np.ndarray  # (M, 2)
    H: np.ndarray  # starting homography, tangent plane -> normalised image
    pixels: np.ndarray  # (M, 2) detected pixels (for plots)
    phases: tuple = ()  # emission phases (row % 4) seen
    rows_certain: bool = True  # False: the dots' rows are known only up to a shift


@dataclass
class PatternFit:
    geometry: pg.LatticeGeometry
    sigma: dict  # parameter -> 1-sigma (step_x, step_y: pitch units; turns: rad, (9,))
    rays: np.ndarray  # (576, 3) final rays, corrections applied
    corrections_mrad: np.ndarray | None  # (576, 2) or None
    homographies: list  # per photo
    per_photo_px: dict  # name -> RMS px
    per_photo_dots: dict  # name -> dots used
    residual_px: list  # per photo (M, 2) residual, px
    residual_mrad: list  # per photo (M, 2) the same as emitter angle, mrad
    rms_px: float
    rms_mrad: float
    parametric_rms_px: float  # before per-dot corrections
    corrections_note: str
    photos: list = field(default_factory=list)  # PhotoData actually used (outliers removed)
    dropped_dots: dict = field(default_factory=dict)  # name -> outliers removed


def find_pattern(
    name: str,
    image: np.ndarray,
    camera,
    ref_rays: np.ndarray,
    min_dots: int = 60,
    max_rms_px: float = 2.0,
) -> PhotoData | str:
    """The pattern's dots in one grey photo, or a one-line reason it is unusable.

    camera: patterntrack.camera.Camera of the photo (approximate is fine);
    ref_rays: (576, 3) starting model rays; max_rms_px: a photo whose dots a
    homography of the starting model cannot explain to this RMS is not of a flat
    surface (or not this pattern)."""
    if image.shape != (camera.height, camera.width):
        return (
            f"image is {image.shape[1]}x{image.shape[0]}, the camera model "
            f"{camera.width}x{camera.height}"
        )
    f_px = 0.5 * (camera.fx + camera.fy)
    # two detection thresholds: a low one finds faint phases, a high one keeps stray
    # texture out of the lattice walk; the better explained result wins
    best, n_found = None, 0
    for nsigma in DETECTION_NSIGMA:
        det = detect_dots(image, nsigma=nsigma)
        n_found = max(n_found, len(det.pixels))
        if len(det.pixels) < min_dots:
            continue
        norm = camera.normalized(det.pixels)
        good = np.isfinite(norm).all(axis=1)
        got = assign_lattice(det.pixels[good], norm[good], ref_rays, f_px)
        if got is None:
            continue
        key = (
            got.rms_px <= max_rms_px,
            len(got.lattice_ids) if got.rms_px <= max_rms_px else -got.rms_px,
        )
        if best is None or key > best[0]:
            best = (key, got)
    if n_found < min_dots:
        return f"no pattern: {n_found} bright dots found, need >= {min_dots}"
    if best is None:
        return f"no pattern: {n_found} dots found but no dot lattice among them"
    a = best[1]
    if len(a.lattice_ids) < min_dots:
        return f"too few pattern dots: {len(a.lattice_ids)} matched, need >= {min_dots}"
    if a.rms_px > max_rms_px:
        return (
            f"not planar (or not this pattern): a homography leaves {a.rms_px:.2f} px RMS "
            f"over {len(a.lattice_ids)} dots (limit {max_rms_px} px)"
        )
    idx = pg.lattice_index()[a.lattice_ids]
    mgx, mgy = set(idx[:, 0].tolist()), set(idx[:, 1].tolist())
    if not ({-1, 1} <= mgx and {-1, 1} <= mgy):
        return (
            "the pattern's outer minigrids are not all in view: which minigrid is which "
            "cannot be told (a shift by one minigrid fits as well)"
        )
    counts = np.bincount(idx[:, 2] % 4, minlength=4)
    phases = tuple(int(k) for k in np.flatnonzero(counts >= 0.05 * len(idx)))
    # rows spanning 0..15 pin them; otherwise a shift by a row or two (to the next
    # phase) maps the visible dots onto lattice dots by a translation a homography absorbs
    rows_certain = bool(idx[:, 2].min() == 0 and idx[:, 2].max() == pg.ROWS - 1)
    return PhotoData(
        name, a.lattice_ids, camera.normalized(a.pixels), a.H, a.pixels, phases, rows_certain
    )


DETECTION_NSIGMA = (5.0, 8.0)
_N_GLOBAL = 2 + pg.N_MINIGRIDS  # step_x, step_y, turns


def _geometry(base: pg.LatticeGeometry, x: np.ndarray) -> pg.LatticeGeometry:
    return base.with_(
        step_x=float(x[0]), step_y=float(x[1]), turns_rad=tuple(float(t) for t in x[2:_N_GLOBAL])
    )


def _h_params(H: np.ndarray) -> np.ndarray:
    return (H / H[2, 2]).ravel()[:8]


def _h_matrix(p: np.ndarray) -> np.ndarray:
    return np.append(p, 1.0).reshape(3, 3)


def _project(H: np.ndarray, rays: np.ndarray) -> np.ndarray:
    return apply_homography(H, pg.gnomonic(rays))


def homography_residuals(rays: np.ndarray, photo: PhotoData, f_px: float):
    """Fit only the photo's homography for fixed model rays (576, 3): (H, residual px (M, 2))."""
    g = pg.gnomonic(rays[photo.lattice_ids])
    H = fit_homography(g, photo.norm)

    def res(p):
        return ((apply_homography(_h_matrix(p), g) - photo.norm) * f_px).ravel()

    sol = least_squares(res, _h_params(H))
    Hf = _h_matrix(sol.x)
    return Hf, res(sol.x).reshape(-1, 2)


def _px_per_mrad(H: np.ndarray, rays: np.ndarray, f_px: float) -> np.ndarray:
    """(N, 2, 2) Jacobian of image position (px) w.r.t. a ray correction (mrad)."""
    base = _project(H, rays)
    J = np.empty((len(rays), 2, 2))
    for k in range(2):
        d = np.zeros((len(rays), 2))
        d[:, k] = 1e-3  # mrad
        J[:, :, k] = (_project(H, pg.apply_corrections(rays, d)) - base) * f_px / 1e-3
    return J


def _to_mrad(J: np.ndarray, r_px: np.ndarray) -> np.ndarray:
    return np.linalg.solve(J, r_px[:, :, None])[:, :, 0]


def fit_pattern(
    photos: list[PhotoData],
    base: pg.LatticeGeometry,
    f_px: float,
    min_photos_per_dot: int = 3,
    outlier_px: float = 4.0,
) -> PatternFit:
    if not photos:
        raise PatternFitError("no usable photos")
    ids = [p.lattice_ids for p in photos]
    P = len(photos)
    keep = [np.ones(len(i), bool) for i in ids]
    x0 = np.concatenate(
        [[base.step_x, base.step_y], np.asarray(base.turns_rad)] + [_h_params(p.H) for p in photos]
    )

    def residuals(x):
        rays = _geometry(base, x).rays()
        out = []
        for k, ph in enumerate(photos):
            H = _h_matrix(x[_N_GLOBAL + 8 * k : _N_GLOBAL + 8 * k + 8])
            lid = ph.lattice_ids[keep[k]]
            out.append(((_project(H, rays[lid]) - ph.norm[keep[k]]) * f_px).ravel())
        return np.concatenate(out)

    x = x0
    for _ in range(3):  # fit, drop gross outliers (mis-detections), refit
        sol = least_squares(residuals, x)
        x = sol.x
        rays = _geometry(base, x).rays()
        changed = False
        for k, ph in enumerate(photos):
            H = _h_matrix(x[_N_GLOBAL + 8 * k : _N_GLOBAL + 8 * k + 8])
            r = np.linalg.norm((_project(H, rays[ph.lattice_ids]) - ph.norm) * f_px, axis=1)
            limit = max(outlier_px, 5.0 * 1.4826 * np.median(r))
            new = r < limit
            changed |= bool((new != keep[k]).any())
            keep[k] = new
        if not changed:
            break
    sol = least_squares(residuals, x)
    x = sol.x
    n_res = sol.fun.size
    dof = max(n_res - x.size, 1)
    s2 = float(sol.fun @ sol.fun) / dof
    try:
        cov = np.linalg.inv(sol.jac.T @ sol.jac) * s2
        sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    except np.linalg.LinAlgError:
        sd = np.full(x.size, np.nan)
    geom = _geometry(base, x)
    sigma = {"step_x": float(sd[0]), "step_y": float(sd[1]), "turns_rad": sd[2:_N_GLOBAL].copy()}
    parametric_rms = float(np.sqrt(2.0 * s2 * dof / n_res))  # per dot, |residual|

    rays = geom.rays()
    kept = [
        PhotoData(p.name, p.lattice_ids[m], p.norm[m], p.H, p.pixels[m], p.phases, p.rows_certain)
        for p, m in zip(photos, keep)
    ]
    Hs = [_h_matrix(x[_N_GLOBAL + 8 * k : _N_GLOBAL + 8 * k + 8]) for k in range(P)]
    corrections, note, rays_final, Hs = _per_dot_corrections(
        kept, rays, Hs, f_px, min_photos_per_dot, s2
    )

    per_px, per_n, res_px, res_mrad = {}, {}, [], []
    sq_px, sq_mrad, n = 0.0, 0.0, 0
    for k, ph in enumerate(kept):
        H, r = homography_residuals(rays_final, ph, f_px)
        Hs[k] = H
        J = _px_per_mrad(H, rays_final[ph.lattice_ids], f_px)
        rm = _to_mrad(J, r)
        per_px[ph.name] = float(np.sqrt(np.mean((r**2).sum(axis=1))))
        per_n[ph.name] = len(ph.lattice_ids)
        res_px.append(r)
        res_mrad.append(rm)
        sq_px += float((r**2).sum())
        sq_mrad += float((rm**2).sum())
        n += len(r)
    return PatternFit(
        geometry=geom,
        sigma=sigma,
        rays=rays_final,
        corrections_mrad=corrections,
        homographies=Hs,
        per_photo_px=per_px,
        per_photo_dots=per_n,
        residual_px=res_px,
        residual_mrad=res_mrad,
        rms_px=float(np.sqrt(sq_px / n)),
        rms_mrad=float(np.sqrt(sq_mrad / n)),
        parametric_rms_px=parametric_rms,
        corrections_note=note,
        photos=kept,
        dropped_dots={p.name: int((~m).sum()) for p, m in zip(photos, keep)},
    )


def _per_dot_corrections(photos, rays, Hs, f_px, min_photos, s2):
    """Per-dot ray corrections where >= min_photos photos see the dot (see module doc)."""
    count = np.zeros(len(rays), int)
    certain = [ph for ph in photos if ph.rows_certain]
    for ph in certain:
        count[ph.lattice_ids] += 1
    eligible = count >= min_photos
    if len(certain) < min_photos or eligible.sum() == 0:
        return (
            None,
            f"no per-dot corrections: they need each dot in >= {min_photos} photos whose "
            f"rows are certain ({len(certain)} of {len(photos)} usable photo(s))",
            rays,
            Hs,
        )
    corr = np.zeros((len(rays), 2))
    sigma_c2 = np.zeros(len(rays))  # variance of each correction estimate, mrad^2 per axis
    for _ in range(4):  # alternate: corrections from residuals, then homographies
        cur = pg.apply_corrections(rays, corr)
        A = np.zeros((len(rays), 2, 2))
        b = np.zeros((len(rays), 2))
        for k, ph in enumerate(photos):
            Hs[k], r = homography_residuals(cur, ph, f_px)
            if not ph.rows_certain:
                continue
            J = _px_per_mrad(Hs[k], cur[ph.lattice_ids], f_px)
            A[ph.lattice_ids] += np.einsum("nji,njk->nik", J, J)
            b[ph.lattice_ids] += np.einsum("nji,nj->ni", J, -r)
        step = np.zeros_like(corr)
        e = np.flatnonzero(eligible)
        step[e] = np.linalg.solve(A[e], b[e][:, :, None])[:, :, 0]
        corr += step
        sigma_c2[e] = s2 * np.trace(np.linalg.inv(A[e]), axis1=1, axis2=2) / 2
    e = np.flatnonzero(eligible)
    # chi-square of the corrections against their estimation noise: 2 dof per dot
    chi2 = float(((corr[e] ** 2).sum(axis=1) / np.maximum(sigma_c2[e], 1e-18)).sum())
    expected = 2.0 * len(e)
    if chi2 < expected + 3.0 * np.sqrt(2.0 * expected):
        return (
            None,
            f"no per-dot corrections: over {len(e)} dots they are at the level of the "
            f"detection noise (chi2 {chi2:.0f} for {expected:.0f} expected from noise)",
            rays,
            Hs,
        )
    rms = float(np.sqrt((corr[e] ** 2).sum(axis=1).mean()))
    noise = float(np.sqrt(2 * sigma_c2[e].mean()))
    return (
        corr,
        f"per-dot corrections on {len(e)} dots seen in >= {min_photos} photos: "
        f"{rms:.3f} mrad RMS (estimation noise {noise:.3f} mrad)",
        pg.apply_corrections(rays, corr),
        Hs,
    )


CANNOT_DETERMINE = (
    "A planar fit (a free homography per photo) cannot determine the pattern's centre "
    "offset (x0, y0) or its angular scale (sphere_scale, and the row pitch dy with it): "
    "they change the rays beyond a homography only to second order, and that trades "
    "against the camera's intrinsics and distortion. They keep the starting model's values."
)


def model_file(fit: PatternFit, start: dict, name: str, camera_note: str) -> dict:
    """The calibrated model as a pattern file (patterntrack-pattern/2): the starting
    model's parameters with the fitted ones replaced, provenance and corrections."""
    params = {k: dict(v) for k, v in start["parameters"].items()}
    g = fit.geometry
    params["minigrid_step_x"].update(
        value=round(g.step_x, 6),
        sigma=round(fit.sigma["step_x"], 6),
        determined_by="fit",
        note=f"gap between minigrids: step - 4 = {g.step_x - 4:.4f} dx",
    )
    params["minigrid_step_y"].update(
        value=round(g.step_y, 6),
        sigma=round(fit.sigma["step_y"], 6),
        determined_by="fit",
        note=f"gap between minigrids: step - 8 = {g.step_y - 8:.4f} dy",
    )
    params["minigrid_turns_mrad"].update(
        value=[round(t * 1e3, 4) for t in g.turns_rad],
        sigma=[round(s * 1e3, 4) for s in fit.sigma["turns_rad"]],
        determined_by="fit",
    )
    return pg.build_model_file(
        g,
        name=name,
        description=start.get("description", ""),
        provenance={
            "source": f"photos of the pattern on a flat surface, starting from model "
            f"{start.get('name', '?')!r}",
            "method": "patterntrack calibrate pattern: dots detected and assigned lattice ids, "
            "least squares over one homography per photo, the two minigrid steps and nine "
            "minigrid turns (sigma from the fit's covariance); " + fit.corrections_note,
            "camera": camera_note,
            "data_used": [
                {
                    "photo": p.name,
                    "dots": int(len(p.lattice_ids)),
                    "rms_px": round(fit.per_photo_px[p.name], 4),
                }
                for p in fit.photos
            ],
            "rms_px": round(fit.rms_px, 4),
            "rms_mrad": round(fit.rms_mrad, 4),
            "cannot_determine": CANNOT_DETERMINE,
        },
        parameters=params,
        corrections_mrad=fit.corrections_mrad,
        default_phase=start.get("default_phase", "rows-2-6-10-14"),
    )
