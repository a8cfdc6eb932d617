"""Lens undistortion before everything else: distorted camera images -> ideal pinhole images.

A calibration with distortion (``plumb_bob`` or ``equidistant``, avoidance.calibration) is
turned into a *pinhole* calibration of the same cameras (same poses, same resolution, no
distortion), and each frame's images are remapped onto it (``cv2.initUndistortRectifyMap`` /
``cv2.fisheye.initUndistortRectifyMap``: RGB bilinear, oracle depth nearest; z-depth is along
the same optical axis in both). The rest of the stack (stereo rectification of the overlap,
the CNN, bearings, the avoidance law) then sees only the pinhole rig: its overlap geometry
follows the undistorted rays.

The pinhole camera (chosen per camera, written down here):

* it keeps the lens's full horizontal view on the principal row and its full vertical view
  on the principal column: ``fx = W / (x1 - x0)``, ``fy = H / (y1 - y0)``, where ``x0..x1``
  and ``y0..y1`` bound the rectangle inside the undistorted image of every border pixel (the
  inner envelope). For barrel distortion (every wide lens) that rectangle touches the border
  at the principal row and column, so no pixel of the pinhole image is outside the lens's
  view and no side of the view is cut off; only the corners of the distorted image are lost.
* ``fx != fy`` in general (the pixels are not square): the CNN resizes its input anyway.

With no distortion (plumb_bob, all coefficients zero) the calibration is used as it is and
no image is touched: :attr:`Undistorter.active` is False and :meth:`wrap` returns the source
itself, so a pinhole rig costs nothing.
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
from numpy.typing import NDArray

from avoidance.calibration import CameraCalibration, Matrix, RigCalibration, undistort_points
from avoidance.camera.base import CameraSource, FrameSet
from avoidance.errors import CalibrationError

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]
#: how well (px) the undistortion must invert the lens model on the image border
ROUND_TRIP_TOL_PX = 0.05


def _border(width: int, height: int) -> F64:
    xs, ys = np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64)
    return np.concatenate([
        np.stack([xs, np.zeros_like(xs)], 1), np.stack([xs, np.full_like(xs, height - 1)], 1),
        np.stack([np.zeros_like(ys), ys], 1), np.stack([np.full_like(ys, width - 1), ys], 1),
    ]).reshape(-1, 1, 2)


def _distort(cam: CameraCalibration, xy: F64) -> F64:
    """Normalized undistorted coordinates (N, 2) -> the camera's (distorted) pixels."""
    obj = np.concatenate([xy, np.ones((xy.shape[0], 1))], axis=1).reshape(-1, 1, 3)
    zero = np.zeros(3)
    if cam.distortion_model == "equidistant":
        uv, _ = cv2.fisheye.projectPoints(obj, zero, zero, cam.K, cam.dist)
    else:
        uv, _ = cv2.projectPoints(obj, zero, zero, cam.K, cam.dist)
    return np.asarray(uv, dtype=np.float64).reshape(-1, 2)


def pinhole_camera(cam: CameraCalibration, width: int, height: int, name: str = "camera") -> CameraCalibration:
    """The pinhole camera a distorted one is undistorted onto (see the module docstring)."""
    w, h = width, height
    border = _border(w, h)
    und = undistort_points(cam, border).reshape(-1, 2)
    err = float(np.max(np.abs(_distort(cam, und) - border.reshape(-1, 2))))
    if not math.isfinite(err) or err > ROUND_TRIP_TOL_PX:
        raise CalibrationError(f"camera {name}: its distortion cannot be undistorted: the {cam.distortion_model} "
                               f"model does not invert inside the {w}x{h} image (round trip {err:.3g} px)")
    top, bot = und[:w], und[w:2 * w]
    left, right = und[2 * w:2 * w + h], und[2 * w + h:]
    x0, x1 = float(np.max(left[:, 0])), float(np.min(right[:, 0]))
    y0, y1 = float(np.max(top[:, 1])), float(np.min(bot[:, 1]))
    if not all(math.isfinite(v) for v in (x0, x1, y0, y1)) or x1 <= x0 or y1 <= y0:
        raise CalibrationError(f"camera {name}: its distortion cannot be undistorted to a pinhole view "
                               f"(undistorted border x {x0:.3g}..{x1:.3g}, y {y0:.3g}..{y1:.3g})")
    # pixel centres 0..W-1 span (x0, x1): fx (W - 1) = x1 - x0
    fx, fy = (w - 1) / (x1 - x0), (h - 1) / (y1 - y0)
    cx, cy = -fx * x0, -fy * y0
    k = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    hfov = math.degrees(math.atan((cx + 0.5) / fx) + math.atan((w - 0.5 - cx) / fx))
    vfov = math.degrees(math.atan((cy + 0.5) / fy) + math.atan((h - 0.5 - cy) / fy))
    return CameraCalibration(
        camera_matrix=Matrix.of(k), distortion_model="plumb_bob", distortion_coefficients=Matrix.of(np.zeros((1, 5))),
        hfov_deg=hfov, vfov_deg=vfov, T_body_camera=cam.T_body_camera,
    )


def _maps(src: CameraCalibration, dst: CameraCalibration, size: tuple[int, int]) -> tuple[F32, F32]:
    """Float maps: for each pixel of ``dst`` (pinhole), where it lies in ``src`` (distorted)."""
    eye = np.eye(3)
    if src.distortion_model == "equidistant":
        mx, my = cv2.fisheye.initUndistortRectifyMap(src.K, src.dist, eye, dst.K, size, cv2.CV_32FC1)
    else:
        mx, my = cv2.initUndistortRectifyMap(src.K, src.dist, eye, dst.K, size, cv2.CV_32FC1)
    return np.asarray(mx, dtype=np.float32), np.asarray(my, dtype=np.float32)


class Undistorter:
    """Turns a calibration's distorted images into the pinhole images of :attr:`pinhole`."""

    def __init__(self, calib: RigCalibration) -> None:
        self.source = calib
        self.active = not all(c.is_pinhole for c in calib.cameras.values())
        if not self.active:
            self.pinhole = calib
            return
        cams = {n: pinhole_camera(c, calib.image_width, calib.image_height, n) for n, c in calib.cameras.items()}
        self.pinhole = calib.model_copy(update={"cameras": cams, "rig_name": f"{calib.rig_name} (undistorted)"})
        self._maps: dict[tuple[int, int, int], tuple[F32, F32]] = {}

    def _map(self, cam_id: int, width: int, height: int) -> tuple[F32, F32]:
        key = (cam_id, width, height)
        if key not in self._maps:  # images at another resolution than the calibration: scale the source
            src = self.source if (width, height) == self.source.size else self.source.scaled(width, height)
            self._maps[key] = _maps(src.camera(cam_id), self.pinhole.camera(cam_id), self.pinhole.size)
        return self._maps[key]

    def rgb(self, cam_id: int, img: NDArray[np.uint8]) -> NDArray[np.uint8]:
        """A camera's image on the pinhole camera's grid (the calibration's resolution)."""
        if not self.active:
            return img
        mx, my = self._map(cam_id, img.shape[1], img.shape[0])
        return np.asarray(cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE), dtype=np.uint8)

    def depth(self, cam_id: int, depth: F32) -> F32:
        if not self.active:
            return depth
        mx, my = self._map(cam_id, depth.shape[1], depth.shape[0])
        d = np.asarray(depth, dtype=np.float32)
        return np.asarray(cv2.remap(d, mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE), dtype=np.float32)

    def frame(self, fs: FrameSet) -> FrameSet:
        """The frame set with every image undistorted (in place; the same object is returned)."""
        if self.active:
            for c, im in list(fs.rgb.items()):
                fs.rgb[c] = dataclasses.replace(im, data=self.rgb(c, im.data))
            for c, im in list(fs.depth.items()):
                fs.depth[c] = dataclasses.replace(im, data=self.depth(c, im.data))
        return fs

    def wrap(self, source: CameraSource) -> CameraSource:
        """``source`` whose frame sets come undistorted (``source`` itself when there is nothing to do)."""
        return _UndistortedSource(source, self) if self.active else source


class _UndistortedSource:
    """A camera source whose frame sets pass through an :class:`Undistorter`."""

    def __init__(self, inner: CameraSource, und: Undistorter) -> None:
        self.inner = inner
        self.und = und

    def read(self, timeout_s: float) -> FrameSet | None:
        fs = self.inner.read(timeout_s)
        return None if fs is None else self.und.frame(fs)

    def ack(self, fs: FrameSet, answered: bool) -> None:
        self.inner.ack(fs, answered)

    def close(self) -> None:
        self.inner.close()

    def __getattr__(self, name: str) -> object:  # the inner source's extras (e.g. send_view)
        return getattr(self.inner, name)
