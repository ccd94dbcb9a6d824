"""Dots of a projected LiDAR pattern in a photo of a flat surface, and their lattice ids.

detect_dots: background-subtracted blobs (sub-pixel, intensity-weighted centroids).
assign_lattice: which detection is which lattice dot, with the surface's homography
unknown, any of the four phases present at any brightness, dots cut by the image
border and texture/objects that are not the pattern. Three steps:

1. grow: from a seed detection, walk the lattice's nearest-neighbour steps,
   predicting each neighbour from a local affine fit of the dots already placed;
   the result is integer coordinates (u, v) in a basis the image chose.
2. identify: the integer map from (u, v) to the lattice's (X, R) (column stagger,
   row) and its offset are found by fitting a homography from the reference model's
   tangent-plane coordinates to the dots for every candidate; the minigrid gaps
   make the right one the only one with a small residual.
3. refine: project every model dot through the homography, take the nearest
   detection within a tolerance, refit; a dot matched by two lattice ids is dropped.

Pixels follow the camera.json convention (integers are pixel centres).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from patterntrack import pattern_geometry as pg

__all__ = [
    "Detections",
    "detect_dots",
    "Assignment",
    "assign_lattice",
    "nearest",
    "fit_homography",
    "apply_homography",
]


@dataclass
class Detections:
    pixels: np.ndarray  # (K, 2) sub-pixel centroids
    flux: np.ndarray  # (K,) background-subtracted sum, grey levels
    noise: float  # robust std of the background-subtracted image, grey levels


MERGE_PX = 2.5  # detections closer than this are one dot
MIN_ROUNDNESS = 0.3  # smaller / larger peak curvature of a dot (a ridge has ~0)


def detect_dots(image: np.ndarray, nsigma: float = 5.0, max_area_px: int = 150) -> Detections:
    """Bright compact blobs of a grey image (uint8/uint16 or float, 2-D)."""
    img = np.asarray(image, dtype=np.float32)
    if img.ndim != 2:
        raise ValueError("detect_dots needs a 2-D grey image")
    H, W = img.shape
    # background: a grey opening with a disc wider than a dot (<= 6 px across on the
    # photos) removes the dots and keeps the floor's shading; a box blur smooths it
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (11, 11))
    bg = cv2.blur(cv2.morphologyEx(img, cv2.MORPH_OPEN, disc), (5, 5))
    res = img - bg
    # robust spread of the background-subtracted image: noise plus fine floor texture
    noise = max(float(1.4826 * np.median(np.abs(res - np.median(res)))), 0.5)
    mask = (res > nsigma * noise).astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    x, y, w, h, area = stats.T
    ok = (
        (area >= 2)
        & (area <= max_area_px)
        & (np.maximum(w, h) <= 3 * np.maximum(1, np.minimum(w, h)) + 1)
    )
    # cut by the image border: the centroid would be biased
    ok &= (x > 0) & (y > 0) & (x + w < W) & (y + h < H)
    ok[0] = False  # background
    # intensity-weighted centroids over each blob grown by one pixel (the spot's wings)
    grown = cv2.dilate(labels.astype(np.float32), np.ones((3, 3), np.uint8)).astype(np.int64)
    grown = np.where(labels > 0, labels, grown)
    wgt = np.clip(res, 0, None).astype(np.float64) * (grown > 0)
    yy, xx = np.mgrid[0:H, 0:W]
    s = np.bincount(grown.ravel(), wgt.ravel(), minlength=n)
    sx = np.bincount(grown.ravel(), (wgt * xx).ravel(), minlength=n)
    sy = np.bincount(grown.ravel(), (wgt * yy).ravel(), minlength=n)
    ok &= s > 0
    k = np.flatnonzero(ok)
    pix = np.column_stack([sx[k] / s[k], sy[k] / s[k]])
    flux = s[k]
    sigma = np.clip(np.sqrt(area[k]) / 2.0, 1.0, 3.0)
    pix = _refine_centroids(res, pix, sigma)
    # a faint dot can break into two blobs that refine onto one spot: keep the brighter
    keep = np.ones(len(pix), bool)
    if len(pix) > 1:
        d, nn = nearest(pix, pix, k=2)
        for i in np.argsort(-flux):
            j = nn[i, 1]
            if keep[i] and d[i, 1] < MERGE_PX and flux[j] <= flux[i]:
                keep[j] = False
    pix, flux = pix[keep], flux[keep]
    # texture (wood grain, tile edges) makes ridges: keep blobs round at their centre
    sm = cv2.GaussianBlur(res, (0, 0), 1.2)
    hxx = cv2.Sobel(sm, cv2.CV_32F, 2, 0, ksize=3)
    hyy = cv2.Sobel(sm, cv2.CV_32F, 0, 2, ksize=3)
    hxy = cv2.Sobel(sm, cv2.CV_32F, 1, 1, ksize=3)
    ci = np.round(pix).astype(int)
    a, c, b = (h[ci[:, 1], ci[:, 0]].astype(np.float64) for h in (hxx, hyy, hxy))
    tr, det = a + c, a * c - b * b
    disc = np.sqrt(np.maximum(tr * tr / 4 - det, 0))
    l1, l2 = -(tr / 2 + disc), -(tr / 2 - disc)  # curvatures of the peak, l1 >= l2
    round_ = (l2 > 0) & (l2 > MIN_ROUNDNESS * l1)
    pix, flux = pix[round_], flux[round_]
    return Detections(pix.reshape(-1, 2), flux, noise)


def _refine_centroids(res: np.ndarray, pix: np.ndarray, sigma: np.ndarray, iterations: int = 5):
    """Gaussian-weighted centroids (weight sigma px per dot, re-centred each iteration):
    less sensitive to the threshold and to neighbouring texture than the blob's own
    centroid (on the real photos the pattern fit's RMS drops from 0.52 to 0.48 px)."""
    H, W = res.shape
    half = int(np.ceil(2.5 * sigma.max())) if len(sigma) else 1
    off = np.arange(-half, half + 1)
    p = pix.copy()
    pos = np.clip(res, 0, None)
    for _ in range(iterations):
        ci = np.round(p).astype(int)
        xx = np.clip(ci[:, 0, None, None] + off[None, None, :], 0, W - 1)
        yy = np.clip(ci[:, 1, None, None] + off[None, :, None], 0, H - 1)
        d2 = (xx - p[:, 0, None, None]) ** 2 + (yy - p[:, 1, None, None]) ** 2
        w = pos[yy, xx] * np.exp(-0.5 * d2 / sigma[:, None, None] ** 2)
        sw = w.sum(axis=(1, 2))
        ok = sw > 0
        p[ok, 0] = (w * xx).sum(axis=(1, 2))[ok] / sw[ok]
        p[ok, 1] = (w * yy).sum(axis=(1, 2))[ok] / sw[ok]
    return p


def nearest(points: np.ndarray, queries: np.ndarray, k: int = 1):
    """Distances and indices (Q, k) of the k nearest `points` to each query (brute force;
    a photo holds at most a few thousand blobs)."""
    q = np.atleast_2d(queries)
    d2 = ((q[:, None, :] - points[None, :, :]) ** 2).sum(axis=2)
    k = min(k, len(points))
    idx = (
        np.argpartition(d2, k - 1, axis=1)[:, :k]
        if k < len(points)
        else np.tile(np.arange(len(points)), (len(q), 1))
    )
    part = np.take_along_axis(d2, idx, axis=1)
    order = np.argsort(part, axis=1)
    idx = np.take_along_axis(idx, order, axis=1)
    return np.sqrt(np.take_along_axis(part, order, axis=1)), idx


def fit_homography(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Least-squares (normalised DLT) homography mapping (N, 2) src to dst, N >= 4."""
    src, dst = np.asarray(src, float), np.asarray(dst, float)

    def norm(p):
        c = p.mean(axis=0)
        s = np.sqrt(2) / max(np.sqrt(((p - c) ** 2).sum(axis=1)).mean(), 1e-12)
        return np.array([[s, 0, -s * c[0]], [0, s, -s * c[1]], [0, 0, 1.0]])

    Ts, Td = norm(src), norm(dst)
    a = (Ts @ np.column_stack([src, np.ones(len(src))]).T).T
    b = (Td @ np.column_stack([dst, np.ones(len(dst))]).T).T
    z = np.zeros((len(a), 3))
    A = np.vstack(
        [
            np.hstack([a, z, -b[:, :1] * a]),
            np.hstack([z, a, -b[:, 1:2] * a]),
        ]
    )
    _, _, vt = np.linalg.svd(A, full_matrices=False)
    Hn = vt[-1].reshape(3, 3)
    Hm = np.linalg.inv(Td) @ Hn @ Ts
    return Hm / Hm[2, 2]


def apply_homography(H: np.ndarray, p: np.ndarray) -> np.ndarray:
    q = np.column_stack([p, np.ones(len(p))]) @ H.T
    return q[:, :2] / q[:, 2:3]


# the lattice's integer coordinates: X = 8 (mx + 1) + 2 c + [r even], R = 16 (my + 1) + r
def _lattice_xr() -> np.ndarray:
    mx, my, r, c = pg.lattice_index().T
    return np.column_stack([8 * (mx + 1) + 2 * c + (r % 2 == 0), 16 * (my + 1) + r])


_STEPS = sorted(
    [(du, dv) for du in range(-2, 3) for dv in range(-2, 3) if (du, dv) != (0, 0)],
    key=lambda s: s[0] ** 2 + s[1] ** 2,
)


def _grow(pix: np.ndarray, seed: int, tol: float):
    """({(u, v): detection index}, basis (2, 2): image vectors of the u and v steps),
    grown from `seed`."""
    base = _seed_basis(pix, seed)
    if base is None:
        return {(0, 0): seed}, None
    placed = {(0, 0): seed}
    used = np.zeros(len(pix), bool)
    used[seed] = True
    frontier = [(0, 0)]
    steps = np.array(_STEPS)
    while frontier:
        nxt = []
        for uv in frontier:
            targets = [(uv[0] + du, uv[1] + dv) for du, dv in _STEPS]
            todo = [i for i, q in enumerate(targets) if q not in placed]
            if not todo:
                continue
            A, local_pitch = _local_affine(placed, pix, uv, base)
            pred = (np.array(uv) + steps[todo]) @ A[:2] + A[2]
            dd, cand = nearest(pix, pred, k=4)
            for row, i in enumerate(todo):
                q = targets[i]
                if q in placed:
                    continue
                free = [(x, c) for x, c in zip(dd[row], cand[row]) if not used[c]]
                if not free:
                    continue
                best_d, best = free[0]
                second = free[1][0] if len(free) > 1 else np.inf
                if best_d < tol * local_pitch and second > 1.5 * best_d:
                    placed[q] = int(best)
                    used[best] = True
                    nxt.append(q)
        frontier = nxt
    return placed, base


def _seed_basis(pix: np.ndarray, seed: int) -> np.ndarray | None:
    """(2, 2) columns: two image vectors spanning the lattice at `seed`: the pair of
    its 8 nearest neighbour vectors whose small combinations (+-a, +-b, +-(a+b),
    +-(a-b)) explain most of the others (a stray blob explains few)."""
    _, nn = nearest(pix, pix[seed], k=9)
    vecs = pix[nn[0, 1:]] - pix[seed]
    best, best_key = None, None
    for i, p in enumerate(vecs):
        for q in vecs[i + 1 :]:
            lp, lq = np.linalg.norm(p), np.linalg.norm(q)
            if abs(p @ q) > 0.9 * lp * lq:
                continue
            combos = np.array([p, q, p + q, p - q])
            combos = np.vstack([combos, -combos])
            d = np.linalg.norm(vecs[:, None, :] - combos[None, :, :], axis=2).min(axis=1)
            explained = int((d < 0.2 * min(lp, lq)).sum())
            key = (explained, -(lp + lq))
            if best_key is None or key > best_key:
                best, best_key = np.column_stack([p, q]), key
    if best is None or best_key[0] < 4:
        return None
    return best


def _local_affine(placed, pix, uv, base):
    """(3, 2) affine (u, v, 1) -> image near lattice node uv from the placed nodes
    within 3 steps, and the local pitch (shortest basis step length)."""
    near = [
        (k, placed[k])
        for k in ((uv[0] + i, uv[1] + j) for i in range(-3, 4) for j in range(-3, 4))
        if k in placed
    ]
    if len(near) >= 4:
        q = np.array([k for k, _ in near], dtype=float)
        A = np.column_stack([q, np.ones(len(q))])
        AtA = A.T @ A
        q0 = q - q.mean(axis=0)
        if np.linalg.det(q0.T @ q0) > 1e-6 * len(q) ** 2:  # not all on one line
            sol = np.linalg.solve(AtA, A.T @ pix[[i for _, i in near]])
            return sol, float(np.linalg.norm(sol[:2], axis=1).min())
    origin = pix[placed[uv]] - np.array(uv, float) @ base.T
    return np.vstack([base.T, origin]), float(np.linalg.norm(base, axis=0).min())


# Lattice vectors in (X, R) (X + R even) short enough to be a nearest-neighbour step
# of the visible dots: all four phases (index-2 basis), two phases two rows apart
# (index 4) or one phase (index 8, its 4 x 4 grids).
_SHORT = [
    (x, r) for x in range(-2, 3) for r in range(-4, 5) if (x + r) % 2 == 0 and (x, r) != (0, 0)
]
_MAPS = [
    np.array([p, q]).T
    for p in _SHORT
    for q in _SHORT
    if abs(p[0] * q[1] - p[1] * q[0]) in (2, 4, 8)
]
_PLANE_PER_XR = np.diag([0.5, 0.31])  # (X, R) step -> published plane units (dx)
MAX_ANISOTROPY = 3.0  # a view up to ~70 deg oblique stretches the lattice by <= 3


def _score(r: np.ndarray, cap: float) -> float:
    return float(np.sqrt(np.mean(np.minimum(r, cap) ** 2)))


def _plausible_maps(base: np.ndarray) -> list[np.ndarray]:
    """Maps whose implied plane -> image affine is not more anisotropic than a real
    view makes it, the least anisotropic first."""
    out = []
    for M in _MAPS:
        A = base @ np.linalg.inv(_PLANE_PER_XR @ M)
        sv = np.linalg.svd(A, compute_uv=False)
        if sv[0] / sv[1] < MAX_ANISOTROPY:
            out.append((sv[0] / sv[1], M))
    out.sort(key=lambda t: t[0])
    return [M for _, M in out]


@dataclass
class Assignment:
    lattice_ids: np.ndarray  # (M,) lattice ids of the matched dots
    pixels: np.ndarray  # (M, 2) their detections
    H: np.ndarray  # tangent-plane (reference rays) -> undistorted normalised image
    rms_px: float  # of the reference model after refinement
    grown: int  # dots reached by the lattice walk
    runner_up_ratio: float  # residual of the second-best identification / best


def assign_lattice(
    pix_px: np.ndarray,
    norm: np.ndarray,
    ref_rays: np.ndarray,
    f_px: float,
    tol: float = 0.45,
    match_tol: float = 0.3,
) -> Assignment | None:
    """Lattice ids of detections. pix_px (K, 2) pixels, norm (K, 2) their undistorted
    normalised coordinates, ref_rays (576, 3) a reference model's rays in lattice
    order, f_px the focal length (px per normalised unit). None if no lattice is found."""
    if len(pix_px) < 12:
        return None
    centre = np.median(norm, axis=0)
    order = np.argsort(((norm - centre) ** 2).sum(axis=1))
    best_grow: dict = {}
    basis = None
    for seed in order[:5]:  # a seed on a stray blob grows nothing; try a few
        g, b = _grow(norm, int(seed), tol)
        if len(g) > len(best_grow):
            best_grow, basis = g, b
        if len(g) > 0.5 * len(norm):
            break
    if len(best_grow) < 12 or basis is None:
        return None
    uv = np.array(list(best_grow.keys()), dtype=int)
    det = np.array(list(best_grow.values()), dtype=int)
    xr_all = _lattice_xr()
    lut = -np.ones((24, 48), dtype=int)
    lut[xr_all[:, 0], xr_all[:, 1]] = np.arange(len(xr_all))
    g = pg.gnomonic(ref_rays)
    # a wrong identification (a row or column off) moves only the dots next to the
    # minigrid gaps, a minority: score by the mean square residual, each capped at a
    # quarter of the dot spacing so that strays do not dominate
    cap = 0.25 * float(np.median(nearest(norm, norm, k=2)[0][:, 1]))
    scored = []
    # score on a spread subsample (speed); the best few are refined on all dots
    sub = np.arange(len(uv)) if len(uv) <= 160 else np.linspace(0, len(uv) - 1, 160).astype(int)
    for M in _plausible_maps(basis):
        xr = uv @ M.T
        # a few grown blobs may be strays beyond the pattern: robust extent
        lo = np.percentile(xr, 1.5, axis=0).astype(int)
        hi = np.percentile(xr, 98.5, axis=0).astype(int)
        for tx in range(-lo[0] - 2, 24 - hi[0] + 3):
            for ty in range(-lo[1] - 2, 48 - hi[1] + 3):
                q = xr + (tx, ty)
                ok = (q[:, 0] >= 0) & (q[:, 0] < 24) & (q[:, 1] >= 0) & (q[:, 1] < 48)
                if ok.mean() < 0.9:
                    continue
                ids = np.full(len(q), -1)
                ids[ok] = lut[q[ok, 0], q[ok, 1]]
                if (ids[ok] < 0).any():
                    continue  # wrong stagger parity
                sel = sub[ids[sub] >= 0]
                H = fit_homography(g[ids[sel]], norm[det[sel]])
                r = np.linalg.norm(apply_homography(H, g[ids[sel]]) - norm[det[sel]], axis=1)
                scored.append((_score(r, cap), ids))
    if not scored:
        return None
    scored.sort(key=lambda s: s[0])
    final = []
    for _, ids in scored[:5]:
        sel = ids >= 0
        for _ in range(3):  # a walk that slipped at a gap leaves a part off: drop it
            H = fit_homography(g[ids[sel]], norm[det[sel]])
            r = np.linalg.norm(apply_homography(H, g[ids]) - norm[det], axis=1)
            inl = (ids >= 0) & (r < cap)
            if inl.sum() < 8:
                break
            sel = inl
        final.append((_score(r[ids >= 0], cap), H))
    final.sort(key=lambda s: s[0])
    best_med, H = final[0]
    runner = final[1][0] / max(best_med, 1e-12) if len(final) > 1 else np.inf
    ids, pix_sel, H, rms = _refine(H, g, norm, pix_px, f_px, match_tol)
    if ids is None:
        return None
    return Assignment(ids, pix_sel, H, rms, len(best_grow), runner)


def _refine(H, g, norm, pix_px, f_px, match_tol):
    ids = pix_sel = None
    rms = np.inf
    for _ in range(4):
        proj = apply_homography(H, g)
        # local pitch of the projected lattice (normalised units) per dot
        d_nn, _ = nearest(proj, proj, k=2)
        pitch = d_nn[:, 1]
        dist, k = nearest(norm, proj)
        dist, k = dist[:, 0], k[:, 0]
        ok = dist < match_tol * pitch
        # a detection claimed by two lattice dots belongs to neither
        dup = np.bincount(k[ok], minlength=len(norm)) > 1
        ok &= ~dup[k]
        if ok.sum() < 8:
            return None, None, H, np.inf
        lid = np.flatnonzero(ok)
        H = fit_homography(g[lid], norm[k[lid]])
        r = np.linalg.norm(apply_homography(H, g[lid]) - norm[k[lid]], axis=1) * f_px
        rms = float(np.sqrt(np.mean(r**2)))
        ids, pix_sel = lid, pix_px[k[lid]]
    return ids, pix_sel, H, rms
