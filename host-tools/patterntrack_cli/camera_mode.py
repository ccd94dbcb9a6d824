"""Fitting a calibrated camera model to the mode patterntrackd streams in.

`calibrate intrinsics` fits a model at the photos' size (e.g. 1440 x 810); the daemon
refuses a camera.json of any size but its configured mode (640 x 360). When the mode
is a pure resize of the same view (same sensor crop, so the same aspect ratio), the
model carries over exactly: focal lengths and principal point scale with the image
(pixel centres at +0.5), and the pinhole (k1 k2 p1 p2 k3) and fisheye (k1..k4)
coefficients act on normalised coordinates, which a resize does not change. A mode
of another aspect ratio crops the sensor differently: no rescaling can recover that
model, so it is refused with what to do instead.
"""

from __future__ import annotations

from patterntrack.camera import Camera

# Largest aspect mismatch, in target pixels, still taken as a pure resize (rounding
# of the mode's size: 1440 x 810 -> 640 x 360 is exact; 1456 x 819 -> 640 x 360 is off
# by 0.01 px).
ASPECT_TOLERANCE_PX = 0.5


class CameraModeError(ValueError):
    """The camera model cannot be used at the requested size."""


def fit_to_mode(cam: Camera, width: int, height: int, source: str = "camera.json") -> Camera:
    """`cam` at width x height: itself when the size matches, rescaled for a pure
    resize of the same view; raises CameraModeError otherwise."""
    if (cam.width, cam.height) == (width, height):
        return cam
    s = width / cam.width
    if abs(cam.height * s - height) > ASPECT_TOLERANCE_PX:
        raise CameraModeError(
            f"{source} is {cam.width}x{cam.height} but the daemon streams {width}x{height}, "
            "another aspect ratio (another crop of the sensor), so the model cannot be "
            f"rescaled: calibrate from photos taken in the {width}x{height} mode (or the "
            "same crop at any size)"
        )
    out = cam.scaled(width, height)
    out.extra = dict(getattr(cam, "extra", {}) or {})
    out.extra["scaled_from"] = [cam.width, cam.height]
    return out


def describe_rescale(cam: Camera, fitted: Camera, source: str) -> str:
    return (
        f"{source} is {cam.width}x{cam.height}; the daemon streams "
        f"{fitted.width}x{fitted.height}: rescaled (exact for a resize of the same view): "
        f"fx {fitted.fx:.2f} fy {fitted.fy:.2f} cx {fitted.cx:.2f} cy {fitted.cy:.2f}"
    )
