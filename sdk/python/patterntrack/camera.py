"""Camera intrinsics (`camera.json`) and projection with OpenCV's lens models.

camera.json
-----------
One JSON object, the intrinsics of the module's IR camera for the frames stored
beside it. The format and its checks have one definition, the SDK's C++ camera
model (sdk/core/include/patterntrack/camera_model.h), which the firmware uses and
this module calls through the binding; tests/vectors/camera/ pins the verdicts of
both::

    {"width": 640, "height": 360,          # image size in pixels, integers in 1..65535
     "fx": 500.0, "fy": 500.0,             # focal lengths in pixels, > 0
     "cx": 319.5, "cy": 179.5,             # principal point in pixels
     "model": "pinhole" | "fisheye",
     "dist": [...]}                        # distortion coefficients, OpenCV order

Pixel coordinates follow OpenCV: (u, v) = (column, row); integer values are
pixel *centres*, so pixel (0, 0) covers [-0.5, 0.5) x [-0.5, 0.5) and the image
covers u in [-0.5, width - 0.5), v in [-0.5, height - 0.5).

Camera frame: x right, y down, z forward (optical axis), metres. A point
(X, Y, Z) with Z > 0 has normalised coordinates x = X / Z, y = Y / Z, r^2 = x^2 + y^2.

``"pinhole"`` (OpenCV's standard model, cv::projectPoints): ``dist`` holds
0 to 5 numbers (k1, k2, p1, p2, k3); missing trailing ones are 0::

    radial = 1 + k1 r^2 + k2 r^4 + k3 r^6
    x' = x radial + 2 p1 x y + p2 (r^2 + 2 x^2)
    y' = y radial + p1 (r^2 + 2 y^2) + 2 p2 x y
    u = fx x' + cx,   v = fy y' + cy

``"fisheye"`` (OpenCV's equidistant model, cv::fisheye::projectPoints):
``dist`` holds 0 to 4 numbers (k1, k2, k3, k4); missing ones are 0::

    theta = atan(r)
    theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)
    x' = (theta_d / r) x,   y' = (theta_d / r) y      (x' = x, y' = y at r = 0)
    u = fx x' + cx,   v = fy y' + cy

No skew. Validity: a point projects only when Z > 0 and its radius (r for
pinhole, theta for fisheye) lies below ``max_radius``, the first radius at which
the radial distortion stops increasing monotonically (capped at r = 10 for
pinhole, theta = pi/2 for fisheye). Past it a polynomial lens model folds back
into the image and would give wrong pixels; such points project to NaN instead.
Unprojection inverts the model iteratively (cv::undistortPoints with tight
criteria) and returns NaN for pixels whose inverse does not reproject within
1e-3 px (outside the model's valid field).

Every key above is required and numbers must be finite (JSON has no NaN or
infinity). Unknown keys in camera.json are ignored (they are kept in ``extra`` and
written back by ``save``).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

__all__ = ["Camera", "CameraError", "MODELS"]

MODELS = {"pinhole": 5, "fisheye": 4}  # model name -> maximum number of dist coefficients
_KEYS = ("width", "height", "fx", "fy", "cx", "cy", "model", "dist")
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14)
_UNPROJECT_TOL_PX = 1e-3


class CameraError(ValueError):
    """Malformed camera intrinsics; the message names the source and the problem."""


def _plain(v):
    """JSON form of numpy values (json.dumps calls this for what it cannot encode)."""
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    raise TypeError(f"not a JSON value: {v!r}")


def _parse_text(text: str, source: str) -> dict:
    """Validate camera.json text with the SDK's parser (the one definition of the
    format): its fields, normalised (ints, floats, dist as a list), and max_radius.
    Raises CameraError naming `source`."""
    from . import _core

    try:
        return _core.parse_camera_json(text, source)
    except ValueError as e:
        raise CameraError(str(e)) from None


def _parse(obj, source: str) -> dict:
    """As _parse_text, for camera.json values already in Python (a dict)."""
    try:
        text = json.dumps(obj, default=_plain, allow_nan=False)
    except TypeError as e:
        raise CameraError(f"{source}: {e}") from None
    except ValueError:  # NaN or infinity, which JSON cannot hold
        bad = [k for k in _KEYS if not _all_finite(obj.get(k) if isinstance(obj, dict) else None)]
        raise CameraError(
            f"{source}: {', '.join(repr(k) for k in bad) or 'a value'} must be finite"
        ) from None
    return _parse_text(text, source)


def _all_finite(v) -> bool:
    if isinstance(v, (list, tuple, np.ndarray)):
        return all(_all_finite(x) for x in v)
    if isinstance(v, (float, np.floating)):
        return math.isfinite(float(v))
    return True


@dataclass
class Camera:
    """Intrinsics of one camera; see the module docstring for exact semantics."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    model: str = "pinhole"
    dist: tuple = ()
    extra: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        self.validate()

    # ------------------------------------------------------------------ validation
    def validate(self, source: str = "camera") -> None:
        """Raise CameraError naming `source` if any field is malformed (the SDK's
        camera.json rules); normalises the fields' types."""
        fields = {k: getattr(self, k) for k in _KEYS}
        if isinstance(fields["dist"], tuple):
            fields["dist"] = list(fields["dist"])
        parsed = _parse(fields, source)
        self.width, self.height = parsed["width"], parsed["height"]
        self.fx, self.fy, self.cx, self.cy = (parsed[k] for k in ("fx", "fy", "cx", "cy"))
        self.dist = tuple(parsed["dist"])
        self._max_radius = parsed["max_radius"]
        self._radius_of = (self.model, self.dist)  # what _max_radius was computed for

    # ------------------------------------------------------------------ io
    @classmethod
    def from_dict(cls, obj, source: str = "camera") -> Camera:
        """A camera from camera.json's values; CameraError naming `source` if malformed."""
        return cls._from_parsed(_parse(obj, source), obj)

    @classmethod
    def _from_parsed(cls, parsed: dict, obj: dict) -> Camera:
        cam = cls.__new__(cls)
        cam.width, cam.height = parsed["width"], parsed["height"]
        cam.fx, cam.fy, cam.cx, cam.cy = (parsed[k] for k in ("fx", "fy", "cx", "cy"))
        cam.model, cam.dist = parsed["model"], tuple(parsed["dist"])
        cam.extra = {k: v for k, v in obj.items() if k not in _KEYS}
        cam._max_radius = parsed["max_radius"]
        cam._radius_of = (cam.model, cam.dist)
        return cam

    def to_dict(self) -> dict:
        out = dict(self.extra)
        out.update(
            width=self.width,
            height=self.height,
            fx=self.fx,
            fy=self.fy,
            cx=self.cx,
            cy=self.cy,
            model=self.model,
            dist=list(self.dist),
        )
        return out

    @classmethod
    def load(cls, path) -> Camera:
        """Read and validate a camera.json; errors name the file and the problem."""
        path = Path(path)
        try:
            text = path.read_text()
        except OSError as e:
            raise CameraError(f"{path}: cannot read: {e.strerror or e}") from None
        parsed = _parse_text(text, str(path))  # the firmware's verdict on this very text
        return cls._from_parsed(parsed, json.loads(text))

    def save(self, path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=2) + "\n")

    # ------------------------------------------------------------------ parameters
    @property
    def K(self) -> np.ndarray:
        """3x3 camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist_full(self) -> np.ndarray:
        """Distortion coefficients padded with zeros to the model's full length."""
        n = MODELS[self.model]
        return np.array(list(self.dist) + [0.0] * (n - len(self.dist)), dtype=np.float64)

    @property
    def max_radius(self) -> float:
        """Largest normalised radius (pinhole: r, fisheye: theta) that projects: where
        the radial mapping stops increasing (see the module docstring), computed by
        the SDK's camera model."""
        if getattr(self, "_radius_of", None) != (self.model, tuple(self.dist)):
            self.validate()  # fields changed since they were checked
        return self._max_radius

    # ------------------------------------------------------------------ projection
    def project(self, points) -> np.ndarray:
        """(N, 3) points in the camera frame (metres) -> (N, 2) pixels.

        Rows that cannot be imaged (Z <= 0, outside the model's valid field, or
        non-finite) come back as NaN. Pixels may lie outside the image; use
        `in_image` to test."""
        p = np.asarray(points, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3:
            raise ValueError(f"project: points must have shape (N, 3), got {p.shape}")
        out = np.full((p.shape[0], 2), np.nan)
        with np.errstate(invalid="ignore", divide="ignore"):
            z = p[:, 2]
            ok = np.isfinite(p).all(axis=1) & (z > 0)
            r = np.hypot(p[:, 0], p[:, 1]) / np.where(ok, z, 1.0)
            if self.model == "fisheye":
                r = np.arctan(r)
        ok &= r < self.max_radius
        if not ok.any():
            return out
        q = np.ascontiguousarray(p[ok]).reshape(-1, 1, 3)
        zero = np.zeros(3)
        if self.model == "pinhole":
            px, _ = cv2.projectPoints(q, zero, zero, self.K, self.dist_full)
        else:
            px, _ = cv2.fisheye.projectPoints(q, zero, zero, self.K, self.dist_full)
        out[ok] = px.reshape(-1, 2)
        return out

    def normalized(self, pixels) -> np.ndarray:
        """(N, 2) pixels -> (N, 2) undistorted normalised coordinates (X/Z, Y/Z).

        NaN for pixels outside the model's valid field (see module docstring)."""
        px = np.asarray(pixels, dtype=np.float64)
        if px.ndim != 2 or px.shape[1] != 2:
            raise ValueError(f"unproject: pixels must have shape (N, 2), got {px.shape}")
        out = np.full(px.shape, np.nan)
        ok = np.isfinite(px).all(axis=1)
        if not ok.any():
            return out
        src = np.ascontiguousarray(px[ok]).reshape(-1, 1, 2)
        if self.model == "pinhole":
            xy = cv2.undistortPoints(
                src, self.K, self.dist_full, criteria=_UNDISTORT_CRITERIA
            ).reshape(-1, 2)
        else:
            xy = cv2.fisheye.undistortPoints(
                src, self.K, self.dist_full, criteria=_UNDISTORT_CRITERIA
            ).reshape(-1, 2)
        back = self.project(np.column_stack([xy, np.ones(len(xy))]))
        err = np.linalg.norm(back - px[ok], axis=1)
        xy[~(err < _UNPROJECT_TOL_PX)] = np.nan
        out[ok] = xy
        return out

    def unproject(self, pixels) -> np.ndarray:
        """(N, 2) pixels -> (N, 3) unit rays in the camera frame (NaN where invalid)."""
        xy = self.normalized(pixels)
        rays = np.column_stack([xy, np.ones(len(xy))])
        return rays / np.linalg.norm(rays, axis=1, keepdims=True)

    def in_image(self, pixels, margin: float = 0.0) -> np.ndarray:
        """Boolean mask: pixel lies inside the image shrunk by `margin` pixels."""
        px = np.asarray(pixels, dtype=np.float64)
        with np.errstate(invalid="ignore"):
            return (
                (px[:, 0] >= -0.5 + margin)
                & (px[:, 0] < self.width - 0.5 - margin)
                & (px[:, 1] >= -0.5 + margin)
                & (px[:, 1] < self.height - 0.5 - margin)
            )

    def pixel_grid(self) -> np.ndarray:
        """(height*width, 2) pixel-centre coordinates in row-major order."""
        v, u = np.mgrid[0 : self.height, 0 : self.width]
        return np.column_stack([u.ravel(), v.ravel()]).astype(np.float64)

    def pixel_rays(self) -> np.ndarray:
        """(height, width, 3) unit rays through every pixel centre (camera frame)."""
        return self.unproject(self.pixel_grid()).reshape(self.height, self.width, 3)

    def scaled(self, width: int, height: int) -> Camera:
        """The same lens at another resolution (binning/scaling of the sensor)."""
        sx, sy = width / self.width, height / self.height
        return Camera(
            width,
            height,
            self.fx * sx,
            self.fy * sy,
            (self.cx + 0.5) * sx - 0.5,
            (self.cy + 0.5) * sy - 0.5,
            self.model,
            self.dist,
        )

    @classmethod
    def module_ir(cls, dist=()) -> Camera:
        """Nominal intrinsics of the module's IR camera in its 640x360 mode.

        OV5647 (1.4 um pixels, 2592x1944, 3.63 mm wide) with the camera module's
        stock 3.6 mm f/2.9 lens (53.5 x 41.4 deg, ~65 deg diagonal), read out 2x2
        binned at full width, cropped to 16:9 and scaled to 640x360: effective
        pixel 5.67 um, fx = 3.6 mm / 5.67 um = 635 px; 53.5 x 31.6 deg field."""
        return cls(640, 360, 635.0, 635.0, 319.5, 179.5, "pinhole", tuple(dist))
