"""Metric stereo depth on the overlap of the outward-yawed pair (paper §III-B; gap 2 of docs/stack.md).

Libelas is GPL, so this uses OpenCV's StereoSGBM. Steps:

1. ``cv2.stereoRectify`` on the relative pose derived from both ``T_body_camera`` gives the
   rectifying rotations R1, R2 and the baseline. We keep those rotations but choose our own
   rectified intrinsics: a strip that covers only the angular overlap of the two cameras
   (plus a margin, plus ``num_disparities`` columns on the left so SGBM has room to search).
   The strip's horizontal focal is ``rect_scale`` x the cameras' (vertical: ``rect_vscale``):
   SGBM's sub-pixel disparity is biased toward integers ("pixel locking", ~0.25 px), which
   is a 5 % depth error at 4 px disparity; doubling the horizontal resolution halves it.
   Matching only the strip is what keeps stereo inside the latency budget.
2. StereoSGBM on the grey strips -> disparity -> z in the rectified frame, Z = f·B/d.
3. Mapped back to each camera's own pixels: every original pixel's ray is rotated into the
   rectified frame and looked up (nearest) in the disparity map; the right camera uses a
   right-view disparity made by forward-splatting the left one (z-buffered). The result is
   each camera's z-depth (along its own optical axis), NaN where stereo has no value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from avoidance.calibration import LEFT, RIGHT, RigCalibration, pixel_rays
from avoidance.config import StereoConfig
from avoidance.errors import CalibrationError

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]
U8 = NDArray[np.uint8]

_MODES = {
    "sgbm": cv2.STEREO_SGBM_MODE_SGBM,
    "hh": cv2.STEREO_SGBM_MODE_HH,
    "3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    "hh4": cv2.STEREO_SGBM_MODE_HH4,
}


@dataclass(frozen=True)
class Rectification:
    r1: F64
    r2: F64
    p1: F64
    p2: F64
    size: tuple[int, int]  # (width, height) of the rectified strip
    focal_px: float  # horizontal focal of the strip (disparity -> depth)
    baseline_m: float


def _extent(rays: F64, r: F64) -> tuple[float, float, float, float]:
    """tan-angle bounds (xmin, xmax, ymin, ymax) of a camera's border rays after rotation r."""
    # inner envelope of the image footprint in the rotated frame
    left_edge = (rays[:, 0] @ r.T)
    right_edge = (rays[:, -1] @ r.T)
    top_edge = (rays[0, :] @ r.T)
    bot_edge = (rays[-1, :] @ r.T)

    def t(a: F64, i: int) -> F64:
        return a[:, i] / np.maximum(a[:, 2], 1e-6)

    return (
        float(np.max(t(left_edge, 0))),
        float(np.min(t(right_edge, 0))),
        float(np.max(t(top_edge, 1))),
        float(np.min(t(bot_edge, 1))),
    )


def rectify_overlap(calib: RigCalibration, cfg: StereoConfig) -> Rectification:
    """Rectification of the overlap strip (see the module docstring)."""
    cl, cr = calib.camera(LEFT), calib.camera(RIGHT)
    r, t = calib.relative_pose()
    if float(np.linalg.norm(t)) < 1e-4:
        raise CalibrationError(f"rig '{calib.rig_name}': stereo baseline is zero, cannot match")
    r1, r2, p1, p2, _q, _roi1, _roi2 = cv2.stereoRectify(
        cl.K, cl.dist, cr.K, cr.dist, calib.size, r, t.reshape(3, 1), flags=cv2.CALIB_ZERO_DISPARITY, alpha=0
    )
    r1, r2, p2 = (np.asarray(a, dtype=np.float64) for a in (r1, r2, p2))
    if abs(p2[1, 3]) > abs(p2[0, 3]):
        raise CalibrationError(f"rig '{calib.rig_name}': baseline is vertical; expected a left/right pair")
    baseline = abs(float(p2[0, 3] / p2[0, 0]))
    w, h = calib.size
    lx0, lx1, ly0, ly1 = _extent(pixel_rays(cl, w, h), r1)
    rx0, rx1, ry0, ry1 = _extent(pixel_rays(cr, w, h), r2)
    x0, x1 = max(lx0, rx0), min(lx1, rx1)
    y0, y1 = max(ly0, ry0), min(ly1, ry1)
    if x1 <= x0 or y1 <= y0:
        raise CalibrationError(f"rig '{calib.rig_name}': the two cameras do not overlap")
    m = math.tan(math.radians(cfg.overlap_margin_deg))
    x0, x1, y0, y1 = x0 - m, x1 + m, y0 - m, y1 + m
    f0 = float(0.5 * (cl.K[0, 0] + cr.K[0, 0]))
    f, fy = f0 * cfg.rect_scale, f0 * cfg.rect_vscale
    nd = cfg.num_disparities
    width = int(math.ceil(f * (x1 - x0))) + nd
    height = int(math.ceil(fy * (y1 - y0)))
    cx = -f * x0 + nd
    cy = -fy * y0
    k = np.array([[f, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    p1n = np.hstack([k, np.zeros((3, 1))])
    p2n = p1n.copy()
    p2n[0, 3] = -f * baseline
    return Rectification(r1, r2, p1n, p2n, (width, height), f, baseline)


class StereoDepth:
    """Stereo z-depth for both cameras' pixels from one rgb pair (construct once per rig)."""

    def __init__(self, calib: RigCalibration, cfg: StereoConfig) -> None:
        self.calib = calib
        self.cfg = cfg
        self.rect = rectify_overlap(calib, cfg)
        w, h = calib.size
        sw, sh = self.rect.size
        self._maps = []
        self._back: list[tuple[F32, F32, F32]] = []
        for cam_id, rr, pp in ((LEFT, self.rect.r1, self.rect.p1), (RIGHT, self.rect.r2, self.rect.p2)):
            cam = calib.camera(cam_id)
            self._maps.append(
                cv2.initUndistortRectifyMap(cam.K, cam.dist, rr, pp[:, :3], (sw, sh), cv2.CV_16SC2)
            )
            rays = pixel_rays(cam, w, h) @ rr.T  # rays in the rectified frame
            z = rays[..., 2]
            ok = z > 1e-6
            zs = np.where(ok, z, 1.0)
            mx = np.where(ok, self.rect.focal_px * rays[..., 0] / zs + pp[0, 2], -10.0)
            my = np.where(ok, pp[1, 1] * rays[..., 1] / zs + pp[1, 2], -10.0)
            # z-depth in the camera = Z_rect / ray_z_rect (its ray has unit z in the camera)
            self._back.append((mx.astype(np.float32), my.astype(np.float32), (1.0 / zs).astype(np.float32)))
        self.overlap_mask = {
            cam_id: (
                (self._back[cam_id][0] >= cfg.num_disparities)
                & (self._back[cam_id][0] <= sw - 1)
                & (self._back[cam_id][1] >= 0)
                & (self._back[cam_id][1] <= sh - 1)
            )
            for cam_id in (LEFT, RIGHT)
        }
        bs = cfg.block_size
        self._sgbm = cv2.StereoSGBM.create(
            minDisparity=0,
            numDisparities=cfg.num_disparities,
            blockSize=bs,
            P1=8 * bs * bs,
            P2=32 * bs * bs,
            disp12MaxDiff=1,
            uniquenessRatio=cfg.uniqueness_ratio,
            speckleWindowSize=cfg.speckle_window,
            speckleRange=cfg.speckle_range,
            mode=_MODES[cfg.mode],
        )

    def rectify(self, left_rgb: U8, right_rgb: U8) -> tuple[U8, U8]:
        out: list[U8] = []
        for img, (m1, m2) in zip((left_rgb, right_rgb), self._maps, strict=True):
            grey = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY) if img.ndim == 3 else img
            out.append(np.asarray(cv2.remap(grey, m1, m2, cv2.INTER_LINEAR), dtype=np.uint8))
        return out[0], out[1]

    def disparity(self, left_rgb: U8, right_rgb: U8) -> F32:
        """Left-view disparity of the rectified strip in pixels (<= 0: invalid)."""
        gl, gr = self.rectify(left_rgb, right_rgb)
        d = self._sgbm.compute(gl, gr).astype(np.float32) / 16.0
        d[d < self.cfg.min_disparity_px] = 0.0
        if self.cfg.min_texture > 0.0:
            d[self.texture(gl) < self.cfg.min_texture] = 0.0
        return d

    def texture(self, grey: U8) -> F32:
        """Mean |horizontal gradient| (grey levels per strip pixel) over the matching window.

        The paper drops stereo "in a poor-texture area" (§III-B): SGBM still returns a
        disparity on a uniform sky or wall, a smooth one (so it passes the superpixel
        spread test) and a wrong one, which drags the regression toward s → 0.
        """
        gx = cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=3)
        k = self.cfg.block_size + 2
        return np.asarray(cv2.blur(np.abs(gx), (k, k)), dtype=np.float32) / 4.0

    def _right_view(self, disp: F32) -> F32:
        h, w = disp.shape
        ys, xs = np.nonzero(disp > 0)
        d = disp[ys, xs]
        xr = np.rint(xs - d).astype(np.int64)
        ok = xr >= 0
        out = np.zeros(h * w, dtype=np.float32)
        np.maximum.at(out, ys[ok] * w + xr[ok], d[ok])
        return out.reshape(h, w)

    def compute(self, left_rgb: U8, right_rgb: U8) -> dict[int, F32]:
        """Stereo z-depth (metres, NaN where unknown) on each camera's own pixel grid."""
        if left_rgb.shape[:2] != (self.calib.image_height, self.calib.image_width):
            raise CalibrationError(
                f"image is {left_rgb.shape[1]}x{left_rgb.shape[0]}, calibration is "
                f"{self.calib.image_width}x{self.calib.image_height}"
            )
        disp = self.disparity(left_rgb, right_rgb)
        fb = self.rect.focal_px * self.rect.baseline_m
        out: dict[int, F32] = {}
        for cam_id, dmap in ((LEFT, disp), (RIGHT, self._right_view(disp))):
            mx, my, inv_z = self._back[cam_id]
            d = cv2.remap(dmap, mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
            with np.errstate(divide="ignore"):
                depth = np.where(d > 0, fb / np.maximum(d, 1e-6) * inv_z, np.nan).astype(np.float32)
            out[cam_id] = depth
        return out
