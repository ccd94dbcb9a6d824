"""The viewer phone's depth map as ARKit delivers it, registered to the IR frame.

ARKit's ``sceneDepth`` is a 256x192 float map (metres, Z along the optical axis)
registered to the phone's wide camera; it is fused from the LiDAR's sparse dots
and the camera image, so its error is smooth (spatially correlated) and grows
with range, and it has holes (low confidence at grazing angles, on depth edges,
beyond ~5 m, in random blotches). The host reprojects it into the module's IR
camera with the calibrated extrinsic T_ir_phonecam; calibration error leaves a
small misalignment.

``arkit_depth`` simulates exactly that chain:

1. cast the phone camera's 256x192 pixel rays (its *true* pose, which differs from
   the nominal extrinsic by ``DepthModel.misalign_*``) onto the surface/occluders;
2. add correlated + white noise with sigma(Z) = ``noise_a + noise_b Z^2`` metres;
3. drop holes (grazing > ``max_view_angle``, depth edges, out of range, blotches);
4. back-project every valid sample with the *nominal* extrinsic into the IR frame,
   splat it into the IR image (z-buffer, footprint = local sample spacing) and
   write Z (mm along the IR optical axis) as uint16, 0 = no depth.

The output is at the IR frame's resolution (as docs/design.md's capture folder
specifies: frames/N.depth.png registered to the IR frame). IR pixels outside the
phone camera's field stay 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from ..camera import Camera
from .geometry import Pose, Surface, dot3, first_hit, rotation_about

__all__ = [
    "DepthModel",
    "arkit_depth",
    "misaligned_extrinsic",
    "T_IR_PHONECAM_NOMINAL",
    "PHONE_DEPTH_CAMERA",
]

# Where the phone's wide camera (the frame ARKit depth is registered to) sits in
# the module's IR camera frame: the clip-on holds the IR camera ~3 cm beside and
# ~1 cm above the wide camera, optical axes parallel (mount drawing estimate).
T_IR_PHONECAM_NOMINAL = Pose(np.eye(3), np.array([-0.030, 0.010, 0.002]))

# ARKit sceneDepth intrinsics: the wide camera's 1920x1440 intrinsics (fx ~1590 px)
# scaled to 256x192 -> fx ~212 px, ~62 deg horizontal field.
PHONE_DEPTH_CAMERA = Camera(256, 192, 212.0, 212.0, 127.5, 95.5, "pinhole", ())


@dataclass(frozen=True)
class DepthModel:
    """Error model of ARKit LiDAR depth (iPhone 12-15 Pro class).

    noise_a, noise_b: sigma(Z) = a + b Z^2 m; ~7 mm at 1 m, ~12 mm at 1.5 m, in line
      with published iPhone/iPad LiDAR evaluations (cm-level absolute accuracy,
      few-mm precision on flat targets at 1 m).
    correlated_fraction: share of the variance that is smooth (fusion/upsampling).
    correlation_px: size of the smooth error blobs in depth pixels.
    hole_fraction: random low-confidence blotches (share of pixels).
    max_view_angle_rad: beyond this angle to the surface normal, no depth.
    min_range_m, max_range_m: LiDAR working range.
    misalign_rot_rad, misalign_trans_m: rms calibration error of T_ir_phonecam.
    """

    noise_a: float = 0.003
    noise_b: float = 0.004
    correlated_fraction: float = 0.8
    correlation_px: float = 24.0
    hole_fraction: float = 0.02
    max_view_angle_rad: float = math.radians(80.0)
    min_range_m: float = 0.2
    max_range_m: float = 5.0
    misalign_rot_rad: float = math.radians(0.3)
    misalign_trans_m: float = 0.002
    camera: Camera = field(default_factory=lambda: PHONE_DEPTH_CAMERA)
    T_ir_phonecam: Pose = field(default_factory=lambda: T_IR_PHONECAM_NOMINAL)

    def sigma(self, z) -> np.ndarray:
        return self.noise_a + self.noise_b * np.asarray(z, dtype=np.float64) ** 2


_GRID_CACHE: dict = {}


def _grid(cam: Camera):
    """(normalised coordinates (N, 2), unit rays (N, 3)) of every pixel, cached."""
    key = repr(cam.to_dict())
    if key not in _GRID_CACHE:
        if len(_GRID_CACHE) > 4:
            _GRID_CACHE.clear()
        xy = cam.normalized(cam.pixel_grid())
        rays = np.column_stack([xy, np.ones(len(xy))])
        _GRID_CACHE[key] = (xy, rays / np.linalg.norm(rays, axis=1, keepdims=True))
    return _GRID_CACHE[key]


def _smooth_noise(rng, shape, scale_px: float) -> np.ndarray:
    """Unit-variance smooth Gaussian noise with blobs ~scale_px wide."""
    h, w = shape
    gh, gw = max(int(h / scale_px) + 2, 2), max(int(w / scale_px) + 2, 2)
    coarse = rng.standard_normal((gh, gw)).astype(np.float32)
    fine = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC).astype(np.float64)
    sd = fine.std()
    return fine / sd if sd > 0 else fine


def misaligned_extrinsic(rng: np.random.Generator, model: DepthModel | None = None) -> Pose:
    """A true T_ir_phonecam: the nominal one with a random calibration error (one per
    session: the clip-on does not move on the phone between frames)."""
    m = model or DepthModel()
    nom = m.T_ir_phonecam
    dR = rotation_about(rng.standard_normal(3), rng.normal(0.0, m.misalign_rot_rad))
    return Pose(nom.R @ dR, nom.t + rng.normal(0.0, m.misalign_trans_m, 3))


_CAST_CACHE: dict = {}


def _cast(cam: Camera, T_world_cam: Pose, surface: Surface, occluders, m: DepthModel):
    """True Z (H, W) and the geometric validity mask seen from T_world_cam (cached for a
    static viewer without occluders, the study's case)."""
    key = None
    if not occluders:
        key = (
            T_world_cam.R.tobytes(),
            T_world_cam.t.tobytes(),
            repr(surface),
            repr(cam.to_dict()),
            m.min_range_m,
            m.max_range_m,
            m.max_view_angle_rad,
        )
        if key in _CAST_CACHE:
            return _CAST_CACHE[key]
    rays = _grid(cam)[1]
    d = T_world_cam.rotate(rays)
    o = T_world_cam.t
    s = surface.intersect(o, d)
    cos_view = -dot3(d, surface.normal)
    if occluders:
        so = first_hit(occluders, o, d)
        occ = so < s
        s = np.minimum(s, so)
        cos_view = np.where(occ, 1.0, cos_view)
    z = np.where(np.isfinite(s), s * rays[:, 2], 0.0).reshape(cam.height, cam.width)
    valid = (z > m.min_range_m) & (z < m.max_range_m)
    valid &= (cos_view > math.cos(m.max_view_angle_rad)).reshape(z.shape)
    z.setflags(write=False)
    valid.setflags(write=False)
    if key is not None:
        _CAST_CACHE.clear()
        _CAST_CACHE[key] = (z, valid)
    return z, valid


def arkit_depth(
    ir_camera: Camera,
    T_world_viewer: Pose,
    surface: Surface,
    occluders=(),
    rng: np.random.Generator | None = None,
    model: DepthModel | None = None,
    noise: bool = True,
    T_viewer_phonecam: Pose | None = None,
):
    """Simulated ARKit depth registered to the IR frame.

    Returns (depth_mm (H, W) uint16 at the IR resolution, 0 = none;
             native (192, 256) float64 metres in the phone camera frame, 0 = none;
             T_viewer_phonecam_true, the pose actually used to cast).
    `T_viewer_phonecam` is the true extrinsic (e.g. from ``misaligned_extrinsic``
    once per session); if None and noise is on, one is drawn from `rng`.
    With noise=False (or rng=None) there is no noise, no misalignment and only the
    geometric holes (grazing, range, out of field)."""
    m = model or DepthModel()
    noisy = noise and rng is not None
    T_vc_nom = m.T_ir_phonecam
    if not noisy:
        T_vc_true = T_vc_nom
    elif T_viewer_phonecam is not None:
        T_vc_true = T_viewer_phonecam
    else:
        T_vc_true = misaligned_extrinsic(rng, m)
    cam = m.camera
    z, valid = _cast(cam, T_world_viewer @ T_vc_true, surface, occluders, m)
    valid = valid.copy()  # the cast may be cached
    if noisy:
        sig = m.sigma(z)
        corr = _smooth_noise(rng, z.shape, m.correlation_px)
        white = rng.standard_normal(z.shape)
        fc = m.correlated_fraction
        z = z + sig * (math.sqrt(fc) * corr + math.sqrt(1 - fc) * white)
        blot = _smooth_noise(rng, z.shape, 6.0)
        thr = np.quantile(blot, 1.0 - m.hole_fraction)
        valid &= blot < thr
        # depth edges: ARKit has no confident depth next to discontinuities
        edge = cv2.dilate(
            (
                cv2.Laplacian(np.where(valid, z, 0).astype(np.float32), cv2.CV_32F) ** 2 > 0.01
            ).astype(np.uint8),
            np.ones((3, 3), np.uint8),
        ).astype(bool)
        valid &= ~edge
    native = np.where(valid, z, 0.0)
    depth_mm = _register(native, cam, T_vc_nom, ir_camera)
    return depth_mm, native, T_vc_true


def _grad(a: np.ndarray, axis: int) -> np.ndarray:
    """Central difference along `axis`, one-sided where a neighbour is NaN or missing."""
    a = np.moveaxis(a, axis, 0)
    fwd = np.full(a.shape, np.nan)
    bwd = np.full(a.shape, np.nan)
    fwd[:-1] = a[1:] - a[:-1]
    bwd[1:] = a[1:] - a[:-1]
    g = np.where(np.isnan(fwd), bwd, np.where(np.isnan(bwd), fwd, 0.5 * (fwd + bwd)))
    return np.moveaxis(g, 0, axis)


def _register(native, cam: Camera, T_ir_cam: Pose, ir_camera: Camera) -> np.ndarray:
    """Reproject a depth map (metres, Z in its camera) into the IR image as uint16 mm.

    Each sample is splatted over the IR pixels nearest to it (z-buffered) with a
    first-order Taylor step Z + grad(Z) . (pixel - sample), the gradient taken from
    its neighbours in the native grid, so sloped surfaces carry no staircase bias."""
    H, W = ir_camera.height, ir_camera.width
    h, w = native.shape
    valid = native > 0
    if not valid.any():
        return np.zeros((H, W), dtype=np.uint16)
    xy = _grid(cam)[0]
    z = native.reshape(-1)
    p_ir = T_ir_cam.apply(np.column_stack([xy * z[:, None], z]))
    px = ir_camera.project(p_ir)
    U = np.where(valid, px[:, 0].reshape(h, w), np.nan)
    V = np.where(valid, px[:, 1].reshape(h, w), np.nan)
    Z = np.where(valid, p_ir[:, 2].reshape(h, w), np.nan)
    # d(U, V, Z) / d(column, row) in the native grid (one-sided next to holes)
    dU_c, dV_c, dZ_c = (_grad(a, 1) for a in (U, V, Z))
    dU_r, dV_r, dZ_r = (_grad(a, 0) for a in (U, V, Z))
    det = dU_c * dV_r - dU_r * dV_c
    with np.errstate(invalid="ignore", divide="ignore"):
        gu = (dZ_c * dV_r - dZ_r * dV_c) / det  # dZ / du (IR pixels)
        gv = (dZ_r * dU_c - dZ_c * dU_r) / det  # dZ / dv
        spacing = np.sqrt(np.abs(det))  # IR pixels per native sample
    sel = valid & np.isfinite(U) & np.isfinite(V) & (Z > 0)
    gu = np.where(np.isfinite(gu), gu, 0.0)[sel]
    gv = np.where(np.isfinite(gv), gv, 0.0)[sel]
    spacing = np.where(np.isfinite(spacing), spacing, ir_camera.fx / cam.fx)[sel]
    u0, v0, z0 = U[sel], V[sel], Z[sel]
    half = np.floor(spacing / 2 + 0.5)  # neighbouring rounded samples leave no gap
    rad = int(min(half.max(), 8))
    iu, iv = np.round(u0).astype(int), np.round(v0).astype(int)
    out = np.full((H, W), np.inf)
    for dv in range(-rad, rad + 1):
        for du in range(-rad, rad + 1):
            m = (abs(du) <= half) & (abs(dv) <= half)
            u, v = iu[m] + du, iv[m] + dv
            zz = z0[m] + gu[m] * (u - u0[m]) + gv[m] * (v - v0[m])
            inside = (u >= 0) & (u < W) & (v >= 0) & (v < H) & (zz > 0)
            np.minimum.at(out, (v[inside], u[inside]), zz[inside])
    mm = np.where(np.isfinite(out), np.round(out * 1000.0), 0.0)
    return np.clip(mm, 0, 65535).astype(np.uint16)
