"""Lens distortion of the simulated cameras: OpenCV's plumb_bob and the equidistant fisheye.

PyBullet renders ideal pinholes only. A distorted camera is rendered in two steps:

1. a pinhole image *wider* than the camera (its focal is the camera's, its extent covers the
   undistorted ray of every pixel of the camera, plus one pixel), then
2. ``cv2.remap`` onto the camera's own pixel grid: each pixel looks up its undistorted ray in
   the wide image (RGB bilinear; z-depth nearest, since it is measured along the same optical
   axis in both images).

Models (the names ROS ``camera_calibration`` writes):

* ``plumb_bob``: k1, k2, p1, p2, k3 (OpenCV's radial-tangential model, Kalibr's ``radtan``
  with k3 = 0);
* ``equidistant``: k1, k2, k3, k4 (OpenCV's ``cv2.fisheye``, Kalibr's ``equidistant``):
  ``theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)``.

Undistortion of pixels is iterative (``cv2.undistortPoints`` / ``cv2.fisheye.undistortPoints``
with 100 iterations to 1e-10); :func:`lens_render` checks that the inverse re-distorts to within
0.05 px of every pixel and refuses a calibration whose model folds over inside the image.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
from numpy.typing import NDArray

from vehicle.errors import ConfigError

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]
DistortionModel = Literal["plumb_bob", "equidistant"]
N_COEFFS: dict[str, int] = {"plumb_bob": 5, "equidistant": 4}
_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-10)
#: the wide render is at most this many times the camera's width and height
MAX_RENDER_SCALE = 4.0
ROUND_TRIP_TOL_PX = 0.05


def has_distortion(coeffs: F64, model: str = "plumb_bob") -> bool:
    """Whether a camera is not an ideal pinhole (an equidistant fisheye never is)."""
    return model != "plumb_bob" or bool(np.any(np.asarray(coeffs, dtype=float) != 0.0))


def undistort_pixels(px: F64, k: F64, model: str, coeffs: F64) -> F64:
    """Pixels (N, 2) -> normalized undistorted image coordinates (N, 2) (x/z, y/z)."""
    pts = np.asarray(px, dtype=np.float64).reshape(-1, 1, 2)
    d = np.asarray(coeffs, dtype=np.float64)
    if model == "equidistant":
        out = cv2.fisheye.undistortPoints(pts, k, d, criteria=_CRITERIA)
    else:
        out = cv2.undistortPoints(pts, k, d, criteria=_CRITERIA)
    return np.asarray(out, dtype=np.float64).reshape(-1, 2)


def distort_normalized(xy: F64, k: F64, model: str, coeffs: F64) -> F64:
    """Normalized undistorted coordinates (N, 2) -> pixels (N, 2) of the distorted camera."""
    n = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    obj = np.concatenate([n, np.ones((n.shape[0], 1))], axis=1).reshape(-1, 1, 3)
    d = np.asarray(coeffs, dtype=np.float64)
    zero = np.zeros(3)
    if model == "equidistant":
        uv, _ = cv2.fisheye.projectPoints(obj, zero, zero, k, d)
    else:
        uv, _ = cv2.projectPoints(obj, zero, zero, k, d)
    return np.asarray(uv, dtype=np.float64).reshape(-1, 2)


def border_pixels(width: int, height: int) -> F64:
    """The centres of every pixel on the image border, (N, 2)."""
    xs, ys = np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64)
    top = np.stack([xs, np.zeros_like(xs)], 1)
    bot = np.stack([xs, np.full_like(xs, height - 1)], 1)
    left = np.stack([np.zeros_like(ys), ys], 1)
    right = np.stack([np.full_like(ys, width - 1), ys], 1)
    return np.concatenate([top, bot, left, right])


def pixel_grid(width: int, height: int) -> F64:
    xs, ys = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    return np.stack([xs.ravel(), ys.ravel()], axis=1)


@dataclass(frozen=True)
class LensRender:
    """How one distorted camera is rendered: a wide pinhole image, then a remap."""

    render_k: F64  # 3x3 intrinsics of the wide pinhole render
    render_size: tuple[int, int]  # (width, height) of the wide render
    map_x: F32  # (H, W): x in the wide render of each camera pixel
    map_y: F32

    def apply_rgb(self, wide: NDArray[np.uint8]) -> NDArray[np.uint8]:
        out = cv2.remap(wide, self.map_x, self.map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        return np.asarray(out, dtype=np.uint8)

    def apply_depth(self, wide: F32) -> F32:
        out = cv2.remap(wide, self.map_x, self.map_y, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)
        return np.asarray(out, dtype=np.float32)


def lens_render(k: F64, model: str, coeffs: F64, width: int, height: int, where: str = "camera") -> LensRender:
    """The wide render and the remap of a distorted camera (see the module docstring)."""
    grid = pixel_grid(width, height)
    und = undistort_pixels(grid, k, model, coeffs)
    back = distort_normalized(und, k, model, coeffs)
    err = float(np.max(np.abs(back - grid))) if len(grid) else 0.0
    if not math.isfinite(err) or err > ROUND_TRIP_TOL_PX:
        raise ConfigError(
            f"{where}: the {model} distortion cannot be inverted inside the {width}x{height} image "
            f"(round trip error {err:.3g} px > {ROUND_TRIP_TOL_PX} px): is the model or a coefficient wrong?"
        )
    x0, y0 = und.min(axis=0)
    x1, y1 = und.max(axis=0)
    f = float(min(k[0, 0], k[1, 1]))
    need_w, need_h = f * (x1 - x0), f * (y1 - y0)
    scale = min(1.0, MAX_RENDER_SCALE * width / max(need_w, 1.0), MAX_RENDER_SCALE * height / max(need_h, 1.0))
    f *= scale
    rw = int(math.ceil(f * (x1 - x0))) + 3
    rh = int(math.ceil(f * (y1 - y0))) + 3
    cx, cy = -f * x0 + 1.0, -f * y0 + 1.0
    rk = np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])
    mx = (f * und[:, 0] + cx).reshape(height, width).astype(np.float32)
    my = (f * und[:, 1] + cy).reshape(height, width).astype(np.float32)
    return LensRender(rk, (rw, rh), mx, my)
