"""Hardware checks: every OpenSCAD part renders (per phone model and camera option
where that matters) to a closed, consistently oriented mesh of plausible size, the
layout keeps the camera next to the LiDAR without shadowing its field, and the
filter budget script agrees with hardware/filter-spec.md and the CAD."""

from __future__ import annotations

import ast
import json
import math
import re
import shutil
import struct
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
HW = ROOT / "hardware"
CAD = HW / "cad"
OPENSCAD = shutil.which("openscad")

# Apple tech specs (width, height, depth in mm), kept here independently of phones.scad.
PHONES = {
    "iphone-12-pro-max": (78.1, 160.8, 7.40),
    "iphone-13-pro": (71.5, 146.7, 7.65),
    "iphone-14-pro-max": (77.6, 160.7, 7.85),
}
LIDAR_HALF_FIELD_DEG = 27.5  # half of the ~55 deg pattern field (docs/pattern.md)

# name -> (scad file, defines, (min extent xyz), (max extent xyz))
PARTS: dict[str, tuple[str, dict[str, str], tuple, tuple]] = {}
for _name, (_w, _h, _t) in PHONES.items():
    PARTS[f"clip-{_name}"] = (
        "phone_clip.scad",
        {"PHONE": _name},
        (_w + 2.0, 0.6 * _h, _t + 3.0),
        (_w + 8.0, _h, _t + 12.0),
    )
PARTS["clip-iphone-13-pro-imx296"] = (
    "phone_clip.scad",
    {"PHONE": "iphone-13-pro", "CAMERA": "imx296"},
    (71.5 + 2.0, 40.0, 7.65 + 3.0),
    (71.5 + 8.0, 146.7, 7.65 + 12.0),
)
PARTS["camera-holder-ov5647"] = (
    "camera_holder.scad",
    {"CAMERA": "ov5647"},
    (29, 24, 8),
    (50, 35, 20),
)
PARTS["camera-holder-imx296"] = (
    "camera_holder.scad",
    {"CAMERA": "imx296"},
    (42, 38, 5),
    (65, 48, 20),
)
PARTS["baffle-ov5647"] = ("baffle.scad", {"CAMERA": "ov5647"}, (12.5, 12.5, 3), (25, 25, 10))
PARTS["baffle-imx296"] = ("baffle.scad", {"CAMERA": "imx296"}, (30, 30, 6), (45, 45, 15))
PARTS["pi-carrier"] = ("pi_carrier.scad", {}, (65, 30, 5), (80, 55, 12))
PARTS["csi-strain-relief"] = ("csi_strain_relief.scad", {}, (17, 5, 3), (40, 12, 8))
PARTS["usb-strain-relief"] = ("usb_strain_relief.scad", {}, (24, 5, 5), (45, 12, 15))


# Fit checks: interference.scad renders the pairwise overlaps of the assembled parts
# and a phone dummy; name -> defines. The last one moves the camera into the plateau
# on purpose (no LiDAR-field limit, negative plateau clearance), to prove the check
# sees a collision.
FITS: dict[str, dict[str, str]] = {f"fit-{n}": {"PHONE": f'"{n}"'} for n in PHONES}
FITS["fit-iphone-13-pro-imx296"] = {"PHONE": '"iphone-13-pro"', "CAMERA": '"imx296"'}
FITS["fit-collision-control"] = {
    "PHONE": '"iphone-13-pro"',
    "plateau_clear": "-3",
    "lidar_half_field_deg": "-1",
    "PAIR": "4",
}


# ----------------------------------------------------------------- STL reading
def read_stl(path: Path) -> np.ndarray:
    """Triangles as an (N, 3, 3) float64 array, from an ASCII or binary STL."""
    data = path.read_bytes()
    if len(data) >= 84:
        (n,) = struct.unpack_from("<I", data, 80)
        if len(data) == 84 + 50 * n:
            rec = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
            return np.frombuffer(data, rec, count=n, offset=84)["v"].astype(np.float64)
    text = data.decode("ascii")
    if not text.lstrip().startswith("solid"):
        raise ValueError(f"{path}: neither binary nor ASCII STL")
    nums = re.findall(r"^\s*vertex\s+(\S+)\s+(\S+)\s+(\S+)", text, re.MULTILINE)
    v = np.array(nums, dtype=np.float64)
    if v.size == 0 or len(v) % 3:
        raise ValueError(f"{path}: vertex count {len(v)} is not a positive multiple of 3")
    return v.reshape(-1, 3, 3)


def weld(tris: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shared vertex array and (N, 3) face indices (vertices equal to 1e-5 mm merge)."""
    keys = np.round(tris.reshape(-1, 3) / 1e-5).astype(np.int64)
    verts, inverse = np.unique(keys, axis=0, return_inverse=True)
    return verts * 1e-5, inverse.reshape(-1, 3)


def mesh_problems(tris: np.ndarray) -> list[str]:
    """Reasons the mesh is not a closed, consistently oriented 2-manifold (empty if it is)."""
    problems = []
    verts, faces = weld(tris)
    degenerate = (
        (faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) | (faces[:, 0] == faces[:, 2])
    )
    if degenerate.any():
        problems.append(f"{int(degenerate.sum())} degenerate triangles")
    a, b, c = (verts[faces[:, i]] for i in range(3))
    area2 = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    if (area2 <= 1e-12).any():
        problems.append(f"{int((area2 <= 1e-12).sum())} zero-area triangles")
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    uniq, counts = np.unique(directed, axis=0, return_counts=True)
    if (counts > 1).any():
        problems.append(f"{int((counts > 1).sum())} directed edges used twice (orientation flips)")
    have = {tuple(e) for e in uniq}
    unmatched = sum(1 for e in uniq if (e[1], e[0]) not in have)
    if unmatched:
        problems.append(f"{unmatched} edges without an opposite half-edge (open or non-manifold)")
    undirected = np.sort(directed, axis=1)
    _, ucounts = np.unique(undirected, axis=0, return_counts=True)
    if (ucounts != 2).any():
        problems.append(f"{int((ucounts != 2).sum())} edges not shared by exactly two faces")
    volume = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0
    if volume <= 0:
        problems.append(f"signed volume {volume:.3f} mm^3 is not positive (faces point inwards)")
    return problems


def vertical_hits(tris: np.ndarray, x: float, y: float) -> int:
    """Number of triangles a line parallel to Z through (x, y) passes through."""
    p = tris[:, :, :2]
    d = np.array([x, y])
    v0, v1, v2 = p[:, 0], p[:, 1], p[:, 2]

    def cross(o, q, r):
        return (q[:, 0] - o[:, 0]) * (r[1] - o[:, 1]) - (q[:, 1] - o[:, 1]) * (r[0] - o[:, 0])

    s0, s1, s2 = cross(v0, v1, d), cross(v1, v2, d), cross(v2, v0, d)
    inside = ((s0 > 0) & (s1 > 0) & (s2 > 0)) | ((s0 < 0) & (s1 < 0) & (s2 < 0))
    return int(inside.sum())


# ----------------------------------------------------------------- rendering
def parse_echo(log: str, key: str) -> dict:
    m = re.search(rf"ECHO: {key} = (\[.*\])", log)
    assert m, f"no {key} echo"
    return dict(ast.literal_eval(m.group(1).replace("true", "True").replace("false", "False")))


def render(job: tuple[str, Path]) -> tuple[str, Path, str, int]:
    name, out_dir = job
    if name in FITS:
        scad, defines = "interference.scad", FITS[name]
    else:
        scad, strings, _, _ = PARTS[name]
        defines = {k: f'"{v}"' for k, v in strings.items()}
    out = out_dir / f"{name}.stl"
    # coarser circles for the fit checks keep the run short; parts use 32 segments
    cmd = [OPENSCAD, "-o", str(out), "-D", f"$fn={24 if name in FITS else 32}"]
    for k, v in defines.items():
        cmd += ["-D", f"{k}={v}"]
    cmd.append(str(CAD / scad))
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=240)
    return name, out, proc.stdout + proc.stderr, proc.returncode


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    if OPENSCAD is None:
        pytest.skip("openscad is not installed (Debian package 'openscad', scripts/deps/apt.txt)")
    out_dir = tmp_path_factory.mktemp("stl")
    with ThreadPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(render, [(n, out_dir) for n in [*FITS, *PARTS]]))
    return {name: (out, log, rc) for name, out, log, rc in results}


@pytest.mark.parametrize("name", sorted(PARTS))
def test_part_renders_to_closed_mesh(rendered, name):
    out, log, rc = rendered[name]
    assert rc == 0, f"openscad failed for {name}:\n{log}"
    assert "WARNING" not in log, f"openscad warned for {name}:\n{log}"
    tris = read_stl(out)
    assert len(tris) >= 12
    assert mesh_problems(tris) == []
    _, _, lo, hi = PARTS[name]
    ext = tris.reshape(-1, 3).max(0) - tris.reshape(-1, 3).min(0)
    for axis in range(3):
        assert lo[axis] <= ext[axis] <= hi[axis], f"{name}: extent {ext} outside {lo}..{hi}"


@pytest.mark.parametrize("phone", sorted(PHONES))
def test_clip_layout_keeps_camera_by_the_lidar(rendered, phone):
    out, log, _ = rendered[f"clip-{phone}"]
    lay = parse_echo(log, "PT_LAYOUT")
    assert lay["phone"] == phone and lay["camera"] == "ov5647"
    w, h, _ = PHONES[phone]
    # camera axis straight below the LiDAR and close to it, module outside the LiDAR's field
    assert lay["cam_xy"][0] == pytest.approx(lay["lidar_xy"][0])
    assert 10.0 < lay["baseline_mm"] < 30.0
    assert lay["lidar_clear_deg"] > LIDAR_HALF_FIELD_DEG
    assert lay["pi_on_clip"] is True
    assert lay["clip_len"] <= h - 4.0
    tris = read_stl(out)
    # the LiDAR window is uncovered (the clip has its plateau cut-out there) ...
    lx, ly = lay["lidar_xy"]
    for dx, dy in [(0, 0), (3, 0), (-3, 0), (0, 3), (0, -3)]:
        assert vertical_hits(tris, lx + dx, ly + dy) == 0
    # ... while the back plate is under the camera holder
    cx, cy = lay["cam_xy"]
    assert vertical_hits(tris, cx, cy) >= 2


@pytest.mark.parametrize("name", sorted(n for n in FITS if "control" not in n))
def test_assembled_parts_do_not_collide(rendered, name):
    _, log, _ = rendered[name]
    assert "Current top level object is empty" in log, f"{name}: parts overlap:\n{log}"


def test_fit_check_sees_a_collision(rendered):
    out, log, rc = rendered["fit-collision-control"]
    assert rc == 0 and "empty" not in log
    assert mesh_problems(read_stl(out)) == []


def ray_hits(tris: np.ndarray, origin: np.ndarray, direction: np.ndarray) -> bool:
    """True when the ray origin + t * direction (t > 0) crosses any triangle."""
    v0, e1, e2 = tris[:, 0], tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]
    p = np.cross(direction, e2)
    det = np.einsum("ij,ij->i", e1, p)
    ok = np.abs(det) > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = origin - v0
    u = np.einsum("ij,ij->i", s, p) * inv
    q = np.cross(s, e1)
    v = (q @ direction) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    return bool(np.any(ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-9)))


def field_rays(opt: dict, polar_deg: float, n: int = 24):
    """Marginal rays: from the pupil rim towards the same side, at a polar angle."""
    r = opt["pupil_d"] / 2
    th = math.radians(polar_deg)
    for phi in np.linspace(0, 2 * math.pi, n, endpoint=False):
        c, s = math.cos(phi), math.sin(phi)
        origin = np.array([r * c, r * s, opt["pupil_z"]])
        yield origin, np.array([math.sin(th) * c, math.sin(th) * s, math.cos(th)])


@pytest.mark.parametrize("camera", ["ov5647", "imx296"])
def test_holder_and_baffle_clear_the_full_field(rendered, camera):
    opt = parse_echo(rendered[f"baffle-{camera}"][1], "PT_OPTICS")
    holder = read_stl(rendered[f"camera-holder-{camera}"][0])
    baffle = read_stl(rendered[f"baffle-{camera}"][0]) + np.array([0.0, 0.0, opt["baffle_z"]])
    both = np.concatenate([holder, baffle])
    # the corner of the image is not vignetted ...
    for origin, d in field_rays(opt, opt["half_fov_deg"]):
        assert not ray_hits(both, origin, d), f"{camera}: corner ray from {origin} blocked"
    # ... while light from well outside the field is stopped by the baffle
    blocked = [ray_hits(baffle, o, d) for o, d in field_rays(opt, opt["half_fov_deg"] + 15)]
    assert all(blocked), f"{camera}: the baffle does not stop light 15 deg outside the field"


def test_global_shutter_option_moves_out_of_the_lidar_field(rendered):
    lay = parse_echo(rendered["clip-iphone-13-pro-imx296"][1], "PT_LAYOUT")
    assert lay["camera"] == "imx296"
    assert lay["lidar_clear_deg"] >= LIDAR_HALF_FIELD_DEG
    assert lay["pi_on_clip"] is False  # its long lens pushes the Pi off the 6.1-inch phone


def test_stl_reader_detects_open_and_flipped_meshes():
    cube = np.array(
        [
            [[0, 0, 0], [0, 1, 0], [1, 1, 0]],
            [[0, 0, 0], [1, 1, 0], [1, 0, 0]],
            [[0, 0, 1], [1, 0, 1], [1, 1, 1]],
            [[0, 0, 1], [1, 1, 1], [0, 1, 1]],
            [[0, 0, 0], [1, 0, 0], [1, 0, 1]],
            [[0, 0, 0], [1, 0, 1], [0, 0, 1]],
            [[0, 1, 0], [0, 1, 1], [1, 1, 1]],
            [[0, 1, 0], [1, 1, 1], [1, 1, 0]],
            [[0, 0, 0], [0, 0, 1], [0, 1, 1]],
            [[0, 0, 0], [0, 1, 1], [0, 1, 0]],
            [[1, 0, 0], [1, 1, 0], [1, 1, 1]],
            [[1, 0, 0], [1, 1, 1], [1, 0, 1]],
        ],
        dtype=float,
    )
    assert mesh_problems(cube) == []
    assert mesh_problems(cube[:-1])  # open
    flipped = cube.copy()
    flipped[0] = flipped[0][::-1]
    assert mesh_problems(flipped)  # inconsistent orientation
    assert mesh_problems(cube[:, ::-1])  # consistent but inside out


def test_stl_reader_reads_binary(tmp_path):
    tri = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]]], dtype=np.float32)
    body = struct.pack("<3f", 0, 0, 1) + tri.tobytes() + b"\0\0"
    path = tmp_path / "one.stl"
    path.write_bytes(b"\0" * 80 + struct.pack("<I", 1) + body)
    assert np.allclose(read_stl(path), tri)


# ----------------------------------------------------------------- filter budget
def run_budget(*args: str) -> dict:
    proc = subprocess.run(
        [sys.executable, str(HW / "filter_budget.py"), "--json", *args],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    return json.loads(proc.stdout)


def spec_values() -> dict:
    text = (HW / "filter-spec.md").read_text()
    m = re.search(r"```text spec-values\n(.*?)```", text, re.DOTALL)
    assert m, "filter-spec.md lacks its spec-values block"
    return {
        k.strip(): float(v) for k, v in (ln.split("=") for ln in m.group(1).strip().splitlines())
    }


def scad_number(name: str) -> float:
    m = re.search(rf"^{name}\s*=\s*([0-9.]+);", (CAD / "params.scad").read_text(), re.MULTILINE)
    assert m, f"{name} not found in params.scad"
    return float(m.group(1))


def test_filter_budget_matches_the_spec_and_the_cad():
    b = run_budget()
    theta = math.degrees(math.atan(math.hypot(3.76, 2.74) / 2 / 3.60))
    assert b["half_diag_field_deg"] == pytest.approx(theta, abs=1e-6)
    assert b["half_diag_field_deg"] == pytest.approx(scad_number("ov5647_half_diag_fov"), abs=0.01)
    spec = spec_values()
    assert spec["cwl_nm"] == b["spec"]["cwl_nm"]
    assert spec["fwhm_nm"] == b["spec"]["fwhm_nm"]
    assert spec["k_max"] == b["spec"]["k_max"]

    # Independent check of the chosen band at normal incidence and at the corner.
    src_lo, src_hi = 940 - 10 - 1 - 0.07 * 25, 940 + 10 + 1 + 0.07 * 25
    margin = spec["cwl_tol_nm"] + 0.02 * 25 + spec["edge_nm"]
    assert b["source_nm"] == pytest.approx([src_lo, src_hi])
    assert b["margin_nm"] == pytest.approx(margin)
    lo0 = spec["cwl_nm"] - spec["fwhm_nm"] / 2
    hi0 = spec["cwl_nm"] + spec["fwhm_nm"] / 2
    s2 = math.sin(math.radians(theta)) ** 2
    for k in (0.10, spec["k_max"]):
        assert lo0 <= src_lo - margin
        assert hi0 * (1 - k * s2) >= src_hi + margin
    # the worst-case shift at k_max plus the source spread fits inside the FWHM
    worst_shift = spec["cwl_nm"] * spec["k_max"] * s2
    assert spec["fwhm_nm"] >= worst_shift + (src_hi - src_lo) + 2 * margin
    rows = {round(r["k"], 2): r for r in b["rows"]}
    assert rows[spec["k_max"]]["fwhm_nm"] <= spec["fwhm_nm"]
    assert rows[0.25]["spec_covers"] is False  # a low-index filter is rejected, as the spec says
    assert b["spec"]["covers_at_k_max"] is True
    # the filter in the CAD is larger than the clear aperture the field needs
    assert scad_number("baffle_margin_deg") > 0
    assert spec["diameter_mm"] - 2.0 >= b["clear_aperture_mm"]


def test_filter_budget_for_the_global_shutter_lens():
    b = run_budget("--sensor", "5.02", "3.75", "--focal", "6.0", "--f-number", "1.2")
    assert b["half_diag_field_deg"] == pytest.approx(scad_number("imx296_half_diag_fov"), abs=0.01)
    assert b["spec"]["covers_at_k_max"] is True


def test_filter_budget_rejects_bad_input():
    proc = subprocess.run(
        [sys.executable, str(HW / "filter_budget.py"), "--focal", "0"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert "positive" in proc.stderr
