"""Radiometry and the IR sensor: from visible dots to a raw 8- or 16-bit frame.

Signal chain (all per frame, electrons unless stated):

1. Each dot is a narrow beam of power ``Emitter.power_per_dot_w`` (W, during the
   emission window) with Gaussian angular profile ``divergence_fwhm_rad``.
2. At the surface its irradiance at the centre is
   ``E = P cos(incidence) / (2 pi sigma_b^2 r_p^2)`` (W/m^2): it falls with the
   projector range squared and the incidence cosine (``dot_irradiance``).
3. The surface reflects with a BRDF ``f = albedo/pi + gloss (n+2)/(2 pi) cos^n(alpha)``
   (Lambertian at 940 nm plus a Phong lobe for glazed/varnished surfaces; alpha is
   the angle between the mirror direction and the line of sight). The lit
   footprint, a 2-D Gaussian on the surface, is imaged by the lens; the energy the
   viewer collects from one dot is
   ``P t f cos(view) A_aperture / r_v^2 * T_optics * QE / E_photon * vignetting``
   (``dot_electrons``): it falls with the viewer distance squared. Whether the
   *peak* pixel also falls with r_p^2 depends on whether the footprint is resolved:
   its image is the footprint (elongated by 1/cos(incidence), projected through
   the camera's local Jacobian) convolved with the lens/pixel PSF and optional
   defocus (``dot_covariances``).
4. Ambient IR: the scene seen through the 940 nm bandpass filter as a Lambertian
   radiance ``albedo E_ambient / pi`` per pixel (surface, occluders, background),
   integrated over the whole exposure (``ambient_electrons``).
5. Rolling shutter: row r integrates [t0 + r row_time, t0 + r row_time + exposure];
   a dot's energy in a row scales with the overlap of that window with the
   emission window (``row_weights``); a pulse that falls across the readout
   lights only a band of rows (a partial pattern).
6. Sensor: cos^4 vignetting, Poisson shot noise, Gaussian read noise, full-well
   saturation, analog gain, black level, ADC clipping, 8-bit (ADC >> (bits-8)) or
   16-bit (ADC << (16-bits)) output (``expose``).

Per-dot truth from ``render_spots``: the noise-free centroid of each rendered
spot (pixels), its peak electrons and its peak SNR =
``S / sqrt(S + B + read^2 + quant^2)`` with S the dot's own peak electrons and B
everything else in that pixel (ambient, dark current, other dots).

The numbers are estimates for the real parts (OV5647 sensor, 3.6 mm f/2.9 lens,
940 nm bandpass, iPhone LiDAR emitter); each carries its source/justification.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..camera import Camera
from .geometry import Pose, Surface, VisibleDots, dot3, first_hit

__all__ = [
    "SurfacePreset",
    "SURFACE_PRESETS",
    "Emitter",
    "Sensor",
    "Spots",
    "SpotTruth",
    "Exposure",
    "surface_preset",
    "albedo_at",
    "dot_irradiance",
    "dot_electrons",
    "dot_covariances",
    "ambient_electrons",
    "row_weights",
    "render_spots",
    "expose",
    "PHOTON_ENERGY_J",
]

# Photon energy at 940 nm: h c / lambda = 6.626e-34 * 2.998e8 / 940e-9.
PHOTON_ENERGY_J = 6.62607015e-34 * 2.99792458e8 / 940e-9


@dataclass(frozen=True)
class SurfacePreset:
    """Reflectance and lighting of one surface type at 940 nm.

    albedo        diffuse reflectance at 940 nm (0..1)
    gloss         Phong specular weight (0 = perfectly diffuse)
    shininess     Phong exponent n
    texture       relative albedo variation (std) of the procedural texture
    texture_kind  "speckle" | "grain" | "tiles" | "flat"
    ambient_w_m2  ambient irradiance on the surface inside the filter band, W/m^2
    background    radiance of what lies beyond the surface, relative to the surface
    """

    name: str
    albedo: float
    gloss: float
    shininess: float
    texture: float
    texture_kind: str
    ambient_w_m2: float
    background: float = 0.3


# Albedos at 940 nm: most paints, woods and laminates are brighter in the near IR
# than in the visible (organic pigments turn transparent past ~750 nm); blue
# pigments (phthalocyanine, ultramarine) reflect strongly in the NIR; concrete
# stays ~0.2-0.35 (USGS/ASTER spectral libraries: concrete ~0.25-0.35 at 900-1000 nm,
# weathered sidewalk darker). Ambient: indoor LED/fluorescent light has almost no
# 940 nm content; daylight through windows gives ~0.01-0.05 W/m^2 in a 50 nm band
# around 940 nm (solar 940 nm ~0.5 W/m^2/nm direct, cut by the water absorption
# band, x ~5 % indoors). The sidewalk is outdoors: 0.1 W/m^2 in band (overcast dusk);
# it makes the sidewalk the hardest cell, as in the paper. Shade in full daylight
# (~1-2 W/m^2 in band) would swamp the dots; raise ambient_w_m2 to study that.
SURFACE_PRESETS = {
    p.name: p
    for p in (
        SurfacePreset("gray-table", 0.45, 0.03, 20.0, 0.03, "flat", 0.02),
        SurfacePreset("wood-table", 0.55, 0.04, 30.0, 0.10, "grain", 0.02),
        SurfacePreset("tile-floor", 0.60, 0.06, 60.0, 0.05, "tiles", 0.02),
        SurfacePreset("concrete-sidewalk", 0.25, 0.0, 1.0, 0.15, "speckle", 0.10, 0.5),
        SurfacePreset("blue-wall", 0.55, 0.005, 5.0, 0.02, "flat", 0.02),
        SurfacePreset("white-wall", 0.85, 0.005, 5.0, 0.02, "flat", 0.02),
    )
}

# Occluders (hands, cups): skin reflects ~0.5 at 940 nm; a mid value for objects.
OCCLUDER_ALBEDO = 0.4


def surface_preset(name: str) -> SurfacePreset:
    if name not in SURFACE_PRESETS:
        raise ValueError(f"no surface preset {name!r}; one of {', '.join(sorted(SURFACE_PRESETS))}")
    return SURFACE_PRESETS[name]


@dataclass(frozen=True)
class Emitter:
    """The peer's LiDAR dot emitter (power and beam of one emission; which phase each
    emission lights and when: sim.emitter_timing and phase_row_weights).

    power_per_dot_w: average optical power of one dot during the emission window.
      Class 1 at 940 nm allows ~1.2 mW average for a small source (IEC 60825-1:
      0.39 mW x C4, C4 = 10^(0.002 (940-700)) = 3.0); 144 dots x 10 uW = 1.4 mW
      lit in a phase window. Estimate; refine from measurements.
    divergence_fwhm_rad: full-width-half-maximum angular size of one dot. The
      iPhone's VCSEL + diffractive element makes sharp dots; 1.5 mrad gives a ~2 mm
      spot at 1.5 m. Estimate.
    pulse_s: length of the emission window the camera integrates in one slot.
    """

    power_per_dot_w: float = 10e-6
    divergence_fwhm_rad: float = 1.5e-3
    pulse_s: float = 2e-3

    @property
    def sigma_rad(self) -> float:
        return self.divergence_fwhm_rad / (2 * math.sqrt(2 * math.log(2)))


@dataclass(frozen=True)
class Sensor:
    """The module's IR camera: OV5647 behind its 3.6 mm f/2.9 lens and a 940 nm bandpass.

    pixel_pitch_m: OV5647 pixels are 1.4 um; the 640x360 mode bins/scales ~4x from
      the 2592-wide array: 5.67 um effective pixels (fx = f / pitch = 635 px).
    f_number: 2.9 (the OV5647 camera module's stock lens).
    qe: quantum efficiency at 940 nm. Small-pixel silicon CMOS sensors reach only
      ~5-10 % at 940 nm (absorption length ~50 um vs a few-um epi layer); 7 %.
    optics_transmission: lens (~0.92) x bandpass filter peak (~0.85).
    full_well_e: ~4.5 ke- per 1.4 um pixel; a binned effective pixel ~10 ke-.
    read_noise_e: ~2.5 e- rms at analog gain 4 (typical for this pixel class).
    dark_current_e_s: ~20 e-/s at 40 C (negligible at ms exposures).
    adc_bits: 10-bit RAW10 readout.
    gain_dn_per_e: ADC counts per electron, analog gain 4 x (1023 DN / 10 ke-).
    black_level_dn: OV5647 default black-level pedestal (16 DN at 10 bit).
    exposure_s: every row integrates this long; it must cover the emission window
      plus the readout skew (360 rows x row_time = 7.2 ms) to catch the whole pattern.
    row_time_s: line time of the 640x480 VGA mode (~1 / (90 fps x 560 lines)).
    psf_sigma_px: lens + pixel blur. Diffraction at f/2.9, 940 nm gives an Airy core of
      sigma ~0.42 lambda N = 1.1 um (0.2 px); the pixel aperture adds 0.29 px; lens
      aberrations and the binning/scaling filter dominate: 0.6 px total (estimate).
    focus_distance_m: lens focus for optional defocus blur (None = no defocus).
    output_bits: 8 or 16 (the frame PNG's depth).
    """

    pixel_pitch_m: float = 5.67e-6
    f_number: float = 2.9
    qe: float = 0.07
    optics_transmission: float = 0.78
    full_well_e: float = 10000.0
    read_noise_e: float = 2.5
    dark_current_e_s: float = 20.0
    adc_bits: int = 10
    gain_dn_per_e: float = 4 * 1023 / 10000.0
    black_level_dn: float = 16.0
    exposure_s: float = 10e-3
    row_time_s: float = 20e-6
    psf_sigma_px: float = 0.6
    focus_distance_m: float | None = None
    output_bits: int = 8

    def __post_init__(self) -> None:
        if self.output_bits not in (8, 16):
            raise ValueError(f"output_bits must be 8 or 16, got {self.output_bits}")
        if not 8 <= self.adc_bits <= 16:
            raise ValueError(f"adc_bits must be 8..16, got {self.adc_bits}")

    def with_(self, **kw) -> Sensor:
        return replace(self, **kw)

    def aperture_area_m2(self, camera: Camera) -> float:
        f = camera.fx * self.pixel_pitch_m
        return math.pi * (f / self.f_number / 2) ** 2

    def photons_to_e(self) -> float:
        """Electrons per joule of light arriving at the lens aperture."""
        return self.optics_transmission * self.qe / PHOTON_ENERGY_J

    @property
    def output_step_e(self) -> float:
        """Electrons per least-significant bit of the output image."""
        shift = max(self.adc_bits - self.output_bits, 0)
        return (2**shift) / self.gain_dn_per_e


def vignetting(camera: Camera, pixels) -> np.ndarray:
    """Relative illumination cos^4(field angle) at (N, 2) pixels."""
    rays = camera.unproject(np.asarray(pixels, dtype=np.float64))
    return np.nan_to_num(rays[:, 2] ** 4)


def _hash2(i, j, salt: float) -> np.ndarray:
    """Deterministic pseudo-random values in [0, 1) on integer lattice points."""
    x = np.sin(i * 12.9898 + j * 78.233 + salt * 37.719) * 43758.5453
    return x - np.floor(x)


def _value_noise(x, y, salt: float) -> np.ndarray:
    """Smooth value noise with unit lattice spacing, values in [-0.5, 0.5)."""
    i, j = np.floor(x), np.floor(y)
    fx, fy = x - i, y - j
    fx, fy = fx * fx * (3 - 2 * fx), fy * fy * (3 - 2 * fy)
    a, b = _hash2(i, j, salt), _hash2(i + 1, j, salt)
    c, d = _hash2(i, j + 1, salt), _hash2(i + 1, j + 1, salt)
    return (a + (b - a) * fx) * (1 - fy) + (c + (d - c) * fx) * fy - 0.5


def albedo_at(preset: SurfacePreset, surface: Surface, points_world) -> np.ndarray:
    """Albedo of the surface at (N, 3) world points: preset albedo x texture."""
    rel = np.asarray(points_world, dtype=np.float64) - surface.center
    u, v = dot3(rel, surface.u), dot3(rel, surface.v)
    kind, s = preset.texture_kind, preset.texture
    if kind == "speckle":  # aggregate and pores at 3 mm and 2 cm
        tex = 2.4 * _value_noise(u / 0.003, v / 0.003, 1.0) + 1.2 * _value_noise(
            u / 0.02, v / 0.02, 2.0
        )
    elif kind == "grain":  # wood grain: stretched noise along u
        tex = 2.4 * _value_noise(u / 0.2, v / 0.004, 3.0) + 1.0 * np.sin(v / 0.003)
    elif kind == "tiles":  # 30 cm tiles with 4 mm darker grout lines
        gu = np.abs(((u + 0.15) % 0.30) - 0.15) > 0.148
        gv = np.abs(((v + 0.15) % 0.30) - 0.15) > 0.148
        tex = 1.5 * _value_noise(u / 0.05, v / 0.05, 4.0) - 8.0 * (gu | gv)
    else:
        tex = 2.0 * _value_noise(u / 0.05, v / 0.05, 5.0)
    return np.clip(preset.albedo * (1 + s * tex), 0.01, 0.99)


def dot_irradiance(vis: VisibleDots, emitter: Emitter) -> np.ndarray:
    """Peak irradiance (W/m^2) of each dot's footprint on the surface."""
    sb = emitter.sigma_rad
    return (
        emitter.power_per_dot_w
        * np.cos(vis.incidence)
        / (2 * math.pi * sb**2 * vis.range_projector**2)
    )


def _brdf(preset, albedo, surface, vis, T_world_projector, T_world_viewer) -> np.ndarray:
    n = surface.normal
    w_in = vis.points_world - T_world_projector.t
    w_in /= np.linalg.norm(w_in, axis=1, keepdims=True)
    mirror = w_in - 2 * (w_in @ n)[:, None] * n
    w_out = T_world_viewer.t - vis.points_world
    w_out /= np.linalg.norm(w_out, axis=1, keepdims=True)
    cos_a = np.clip(np.einsum("ij,ij->i", mirror, w_out), 0.0, 1.0)
    spec = preset.gloss * (preset.shininess + 2) / (2 * math.pi) * cos_a**preset.shininess
    return albedo / math.pi + spec


def dot_electrons(
    vis: VisibleDots,
    surface: Surface,
    preset: SurfacePreset,
    T_world_projector: Pose,
    T_world_viewer: Pose,
    camera: Camera,
    sensor: Sensor,
    emitter: Emitter,
) -> np.ndarray:
    """Electrons each visible dot deposits in total if fully lit (no row cut), (K,)."""
    if len(vis) == 0:
        return np.zeros(0)
    albedo = albedo_at(preset, surface, vis.points_world)
    f = _brdf(preset, albedo, surface, vis, T_world_projector, T_world_viewer)
    energy_j = emitter.power_per_dot_w * emitter.pulse_s
    aperture = sensor.aperture_area_m2(camera)
    collected = energy_j * f * np.cos(vis.view_angle) * aperture / vis.range_viewer**2
    return collected * sensor.photons_to_e() * vignetting(camera, vis.pixels)


def _projection_jacobian(camera: Camera, points) -> np.ndarray:
    """(K, 2, 3) d pixel / d point by central differences (works for any lens model)."""
    p = np.asarray(points, dtype=np.float64)
    h = 1e-6 * np.maximum(np.linalg.norm(p, axis=1), 1e-3)
    J = np.empty((len(p), 2, 3))
    for k in range(3):
        dp = np.zeros_like(p)
        dp[:, k] = h
        J[:, :, k] = (camera.project(p + dp) - camera.project(p - dp)) / (2 * h)[:, None]
    return J


def dot_covariances(
    vis: VisibleDots,
    surface: Surface,
    T_world_projector: Pose,
    T_world_viewer: Pose,
    camera: Camera,
    sensor: Sensor,
    emitter: Emitter,
) -> np.ndarray:
    """(K, 2, 2) image covariance (px^2) of each dot: footprint + PSF + defocus."""
    K = len(vis)
    if K == 0:
        return np.zeros((0, 2, 2))
    n = surface.normal
    d_in = vis.points_world - T_world_projector.t
    d_in /= np.linalg.norm(d_in, axis=1, keepdims=True)
    a = d_in - (d_in @ n)[:, None] * n  # in-plane direction of incidence
    na = np.linalg.norm(a, axis=1)
    fallback = np.broadcast_to(surface.u, a.shape)
    a = np.where(na[:, None] > 1e-9, a / np.maximum(na, 1e-12)[:, None], fallback)
    b = np.cross(n, a)
    sig = emitter.sigma_rad * vis.range_projector  # beam sigma across the ray, metres
    cos_i = np.maximum(np.cos(vis.incidence), 0.05)
    cov_w = (sig**2 / cos_i**2)[:, None, None] * np.einsum("ki,kj->kij", a, a) + (sig**2)[
        :, None, None
    ] * np.einsum("ki,kj->kij", b, b)
    Rv = T_world_viewer.R.T  # world -> viewer rotation
    cov_v = Rv @ cov_w @ Rv.T
    J = _projection_jacobian(camera, vis.points_viewer)
    cov = J @ cov_v @ np.transpose(J, (0, 2, 1))
    iso = np.full(K, sensor.psf_sigma_px**2)
    if sensor.focus_distance_m is not None:
        f = camera.fx * sensor.pixel_pitch_m
        aperture = f / sensor.f_number
        z = vis.points_viewer[:, 2]
        blur_d = aperture * f * np.abs(1 / sensor.focus_distance_m - 1 / z)  # on the sensor, m
        iso = iso + (blur_d / sensor.pixel_pitch_m / 4) ** 2  # disc of radius R: sigma = R / 2
    cov[:, 0, 0] += iso
    cov[:, 1, 1] += iso
    return cov


_AMBIENT_CACHE: dict = {}


def ambient_electrons(
    camera: Camera,
    sensor: Sensor,
    T_world_viewer: Pose,
    surface: Surface,
    preset: SurfacePreset,
    occluders=(),
    pixel_rays=None,
) -> np.ndarray:
    """(H, W) ambient + dark electrons over the exposure (noise-free).

    `pixel_rays` (H, W, 3) may pass camera.pixel_rays() computed once. The result
    is cached for a static viewer without occluders (treat it as read-only)."""
    key = None
    if not occluders:
        key = (
            T_world_viewer.R.tobytes(),
            T_world_viewer.t.tobytes(),
            repr(surface),
            repr(camera.to_dict()),
            repr(sensor),
            repr(preset),
        )
        if key in _AMBIENT_CACHE:
            return _AMBIENT_CACHE[key]
    rays = camera.pixel_rays() if pixel_rays is None else pixel_rays
    d = T_world_viewer.rotate(rays.reshape(-1, 3))
    o = T_world_viewer.t
    s = surface.intersect(o, d)
    hit = np.isfinite(s)
    radiance_per_e = preset.ambient_w_m2 / math.pi  # W/m^2/sr per unit albedo
    alb = np.full(len(d), preset.albedo * preset.background)
    if hit.any():
        alb[hit] = albedo_at(preset, surface, o + s[hit, None] * d[hit])
    if occluders:
        so = first_hit(occluders, o, d)
        occ = so < s
        alb[occ] = OCCLUDER_ALBEDO
    # Pixel etendue: A_pixel x pi / (4 N^2) (small-angle lens collection).
    etendue = sensor.pixel_pitch_m**2 * math.pi / (4 * sensor.f_number**2)
    power = alb * radiance_per_e * etendue
    cos4 = np.nan_to_num(rays.reshape(-1, 3)[:, 2] ** 4)
    e = power * sensor.exposure_s * sensor.photons_to_e() * cos4
    e += sensor.dark_current_e_s * sensor.exposure_s
    e = e.reshape(camera.height, camera.width)
    e.setflags(write=False)
    if key is not None:
        _AMBIENT_CACHE.clear()
        _AMBIENT_CACHE[key] = e
    return e


def row_weights(height: int, sensor: Sensor, pulse_start_s: float, pulse_s: float) -> np.ndarray:
    """(H,) fraction of an emission window [pulse_start, +pulse_s] (seconds from the
    first row's exposure start) that each row integrates."""
    start = np.arange(height) * sensor.row_time_s
    lo = np.maximum(start, pulse_start_s)
    hi = np.minimum(start + sensor.exposure_s, pulse_start_s + pulse_s)
    return np.clip(hi - lo, 0.0, None) / pulse_s


def phase_row_weights(height: int, sensor: Sensor, timing, frame_start_s: float) -> np.ndarray:
    """(phase_count, H) energy each row integrates of each emission phase, in full
    pulses times the phase's brightness, for a frame whose first row starts its
    exposure at `frame_start_s` on the emitter's clock. `timing` is a
    sim.emitter_timing.EmitterTiming (one phase per emission, in its rotation
    order): a long exposure holds several phases, each with its own weight, and a
    pulse during the readout lights only a band of rows of its phase."""
    w = np.zeros((timing.phase_count, height))
    t1 = frame_start_s + (height - 1) * sensor.row_time_s + sensor.exposure_s
    for _index, phase, start in timing.emissions(frame_start_s, t1):
        rows = row_weights(height, sensor, start - frame_start_s, timing.pulse_s)
        w[phase] += timing.brightness[phase] * rows
    return w


@dataclass
class Spots:
    """One emitter's (or one kind of outlier's) spots to render.

    pixels (K, 2) means, cov (K, 2, 2) px^2, energy_e (K,) total electrons if fully
    lit, rows (H,) rolling-shutter row weights (None = 1 for every row)."""

    pixels: np.ndarray
    cov: np.ndarray
    energy_e: np.ndarray
    rows: np.ndarray | None = None


@dataclass
class SpotTruth:
    """Per-spot results of render_spots (K rows, in Spots order)."""

    centroid: np.ndarray  # (K, 2) noise-free intensity-weighted centroid, NaN if unlit
    peak_e: np.ndarray  # (K,) the spot's own peak electrons
    peak_pixel: np.ndarray  # (K, 2) int (u, v) of that peak
    energy_e: np.ndarray  # (K,) electrons the spot deposits inside the image
    peak_snr: np.ndarray  # (K,) filled by expose()


def render_spots(camera: Camera, spots: list[Spots], nsigma: float = 5.0):
    """Accumulate Gaussian spots into an (H, W) electron image.

    Returns (image_e, [SpotTruth per Spots]). Spots are sampled at pixel centres
    with the analytic normalisation, windowed at `nsigma` of their widest axis."""
    H, W = camera.height, camera.width
    img = np.zeros((H, W))
    truths = []
    for sp in spots:
        K = len(sp.energy_e)
        tr = SpotTruth(
            np.full((K, 2), np.nan),
            np.zeros(K),
            np.zeros((K, 2), dtype=int),
            np.zeros(K),
            np.zeros(K),
        )
        truths.append(tr)
        if K == 0:
            continue
        rows = np.ones(H) if sp.rows is None else np.asarray(sp.rows, dtype=np.float64)
        cov = np.asarray(sp.cov, dtype=np.float64)
        lam_max = np.linalg.eigvalsh(cov)[:, -1]
        r = int(math.ceil(nsigma * math.sqrt(float(lam_max.max())))) + 1
        offs = np.arange(-r, r + 1)
        cu = np.round(sp.pixels[:, 0]).astype(int)
        cv = np.round(sp.pixels[:, 1]).astype(int)
        uu = cu[:, None, None] + offs[None, None, :]  # (K, 1, w)
        vv = cv[:, None, None] + offs[None, :, None]  # (K, w, 1)
        du = uu - sp.pixels[:, 0, None, None]
        dv = vv - sp.pixels[:, 1, None, None]
        inv = np.linalg.inv(cov)
        q = inv[:, 0, 0, None, None] * du**2 + 2 * inv[:, 0, 1, None, None] * du * dv
        q = q + inv[:, 1, 1, None, None] * dv**2
        norm = sp.energy_e / (2 * math.pi * np.sqrt(np.linalg.det(cov)))
        val = norm[:, None, None] * np.exp(-0.5 * q)
        inside = (uu >= 0) & (uu < W) & (vv >= 0) & (vv < H)
        vvc = np.clip(vv, 0, H - 1)
        val = val * rows[vvc] * inside
        uub = np.broadcast_to(uu, val.shape)
        vvb = np.broadcast_to(vvc, val.shape)
        np.add.at(img, (vvb[inside], np.clip(uub, 0, W - 1)[inside]), val[inside])
        tot = val.sum(axis=(1, 2))
        tr.energy_e = tot
        with np.errstate(invalid="ignore", divide="ignore"):
            tr.centroid[:, 0] = np.where(tot > 0, (val * uub).sum(axis=(1, 2)) / tot, np.nan)
            tr.centroid[:, 1] = np.where(tot > 0, (val * vvb).sum(axis=(1, 2)) / tot, np.nan)
        flat = val.reshape(K, -1)
        k = flat.argmax(axis=1)
        tr.peak_e = flat[np.arange(K), k]
        tr.peak_pixel = np.column_stack(
            [uub.reshape(K, -1)[np.arange(K), k], vvb.reshape(K, -1)[np.arange(K), k]]
        )
    return img, truths


@dataclass
class Exposure:
    """A sensor readout: the output image and what went into it."""

    image: np.ndarray  # (H, W) uint8 or uint16
    clean_e: np.ndarray  # (H, W) noise-free electrons (signal + ambient + dark)
    saturated: np.ndarray  # (H, W) bool: clipped at full well or ADC maximum


def expose(
    signal_e: np.ndarray,
    sensor: Sensor,
    rng: np.random.Generator | None,
    truths: list[SpotTruth] = (),
    spot_images_e: np.ndarray | None = None,
) -> Exposure:
    """Read an electron image out through the sensor; rng=None turns noise off.

    Fills each SpotTruth's peak_snr: the spot's peak electrons against the shot
    noise of everything in that pixel, read noise and output quantisation."""
    clean = np.asarray(signal_e, dtype=np.float64)
    if rng is not None:
        e = rng.poisson(np.maximum(clean, 0.0)).astype(np.float64)
        e += rng.normal(0.0, sensor.read_noise_e, clean.shape)
    else:
        e = clean.copy()
    sat = e >= sensor.full_well_e
    e = np.minimum(e, sensor.full_well_e)
    adc_max = 2**sensor.adc_bits - 1
    dn = e * sensor.gain_dn_per_e + sensor.black_level_dn
    sat |= dn >= adc_max
    dn = np.clip(np.round(dn), 0, adc_max)
    if sensor.output_bits == 8:
        img = (dn.astype(np.int64) >> max(sensor.adc_bits - 8, 0)).astype(np.uint8)
    else:
        img = (dn.astype(np.int64) << (16 - sensor.adc_bits)).astype(np.uint16)
    q2 = sensor.output_step_e**2 / 12.0
    for tr in truths:
        if len(tr.peak_e) == 0:
            continue
        total = clean[tr.peak_pixel[:, 1], tr.peak_pixel[:, 0]]
        tr.peak_snr = tr.peak_e / np.sqrt(np.maximum(total, 0) + sensor.read_noise_e**2 + q2)
        tr.peak_snr = np.where(tr.peak_e > 0, tr.peak_snr, 0.0)
    return Exposure(img, clean, sat)
