"""Depth from the vehicle's own motion: one camera, two frames, the pose between them known.

The stereo pair's overlap is a narrow strip in the middle of the view; outside it the
monocular network is the only range, and it loses near surfaces at the sides of the view and
just under the cameras (docs/stack.md, "Eleventh session"). There the vehicle's own motion
gives parallax: a point at distance Z and angle θ from the direction of travel moves by about
b·sin θ / Z rad between two frames a baseline b apart, largest exactly where the overlap does
not reach. This module measures it by a plane sweep: for each of ``n_planes`` depths of the
current camera (uniform in inverse depth), the earlier image is warped onto the current one by
the plane's homography and compared; each pixel takes the depth whose warp matches best.

A pixel is kept only where the match can be trusted: enough texture, a best cost clearly
below the other depths' (``min_ratio``), and enough parallax across the sweep that the depth is
resolved (``min_parallax_px`` between the nearest and the farthest plane). A moving obstacle
breaks the static-world assumption; its depth comes out wrong or unmatched.

Pinhole cameras only (the images the stack gets are undistorted, or the sim's pinhole); the
pose is the autopilot's estimate, world frame of the caller's choice (NED in the stack).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]
U8 = NDArray[np.uint8]


@dataclass(frozen=True)
class SweepParams:
    near_m: float = 0.3
    far_m: float = 8.0
    n_planes: int = 48
    window_px: int = 7
    min_texture: float = 4.0  # grey-level std in the window (0-255)
    min_ratio: float = 0.8  # best cost / best cost away from the winner's neighbours
    min_parallax_px: float = 4.0  # how far a pixel moves between the nearest and farthest plane


def rotation_ned_flu(yaw_rad: float, roll_rad: float = 0.0, pitch_rad: float = 0.0) -> F64:
    """Body (FLU) to NED, from PX4's yaw, roll and pitch (FRD convention)."""
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return rz @ ry @ rx @ np.diag([1.0, -1.0, -1.0])


def relative_camera_pose(r_wb_cur: F64, p_w_cur: F64, r_wb_prev: F64, p_w_prev: F64,
                         r_bc: F64, t_bc: F64) -> tuple[F64, F64]:
    """(R, t) with X_prev_cam = R · X_cur_cam + t, from the body poses in one world frame and the
    camera's mounting (X_body = r_bc · X_cam + t_bc)."""
    r = r_bc.T @ r_wb_prev.T @ r_wb_cur @ r_bc
    t = r_bc.T @ (r_wb_prev.T @ (r_wb_cur @ t_bc + p_w_cur - p_w_prev) - t_bc)
    return r, t


def _normalized(grey: F32, win: int) -> tuple[F32, F32]:
    """(image minus its local mean, divided by its local std) and the local std."""
    k = (win, win)
    mean = cv2.boxFilter(grey, -1, k)
    sq = cv2.boxFilter(grey * grey, -1, k)
    std = np.sqrt(np.maximum(sq - mean * mean, 0.0))
    return ((grey - mean) / np.maximum(std, 1.0)).astype(np.float32), std.astype(np.float32)


def plane_sweep_depth(cur: U8, prev: U8, k: F64, r: F64, t: F64, params: SweepParams) -> F32:
    """z-depth (m) per pixel of ``cur`` from ``prev`` (both grey or RGB, the same camera, pinhole
    ``k``), with X_prev = r · X_cur + t; NaN where it is not trusted."""
    g1 = _grey(cur)
    g0 = _grey(prev)
    h, w = g1.shape
    n1, std1 = _normalized(g1, params.window_px)
    n0, _ = _normalized(g0, params.window_px)
    kinv = np.linalg.inv(k)
    inv = np.linspace(1.0 / params.near_m, 1.0 / params.far_m, params.n_planes)
    costs = np.empty((params.n_planes, h, w), dtype=np.float32)
    box = (params.window_px, params.window_px)
    big = np.float32(1e6)
    valid_ones = np.ones((h, w), dtype=np.float32)
    n_vec = np.array([[0.0, 0.0, 1.0]])
    for i, q in enumerate(inv):
        hmat = k @ (r + t.reshape(3, 1) @ n_vec * q) @ kinv  # cur pixel -> prev pixel
        warped = cv2.warpPerspective(n0, hmat, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                     borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
        inside = cv2.warpPerspective(valid_ones, hmat, (w, h), flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                                     borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
        c = cv2.boxFilter(np.abs(warped - n1), -1, box)
        costs[i] = np.where(inside > 0.5, c, big)
    best = np.argmin(costs, axis=0)
    yy, xx = np.mgrid[0:h, 0:w]
    cb = costs[best, yy, xx]
    # the best cost away from the winner and its neighbours
    masked = costs.copy()
    for d in (-1, 0, 1):
        masked[np.clip(best + d, 0, params.n_planes - 1), yy, xx] = big
    second = masked.min(axis=0)
    # sub-plane refinement: a parabola through the neighbours in inverse depth
    b0 = np.clip(best - 1, 0, params.n_planes - 1)
    b2 = np.clip(best + 1, 0, params.n_planes - 1)
    c0, c2 = costs[b0, yy, xx], costs[b2, yy, xx]
    den = c0 - 2.0 * cb + c2
    frac = np.where((den > 1e-6) & (b0 != best) & (b2 != best) & (c0 < big) & (c2 < big),
                    0.5 * (c0 - c2) / np.maximum(den, 1e-6), 0.0)
    step = inv[1] - inv[0]
    q_best = inv[best] + np.clip(frac, -0.5, 0.5) * step
    depth = (1.0 / np.maximum(q_best, 1e-6)).astype(np.float32)
    # parallax across the sweep: where the nearest and farthest planes send the pixel
    pix = np.stack([xx.ravel(), yy.ravel(), np.ones(h * w)], axis=0).astype(np.float64)
    ends = []
    for q in (inv[0], inv[-1]):
        hmat = k @ (r + t.reshape(3, 1) @ n_vec * q) @ kinv
        p = hmat @ pix
        ends.append(p[:2] / np.where(np.abs(p[2]) > 1e-9, p[2], 1e-9))
    parallax = np.hypot(*(ends[0] - ends[1])).reshape(h, w)
    ok = ((cb < big) & (second < big) & (cb <= params.min_ratio * second)
          & (std1 >= params.min_texture) & (parallax >= params.min_parallax_px)
          & (best > 0) & (best < params.n_planes - 1))
    return np.where(ok, depth, np.nan).astype(np.float32)


def agreeing_depth(z1: F32, z2: F32, tol: float) -> F32:
    """``z1`` where a second sweep against another earlier frame, ``z2``, agrees within ``tol``
    (relative); NaN elsewhere. A wrong match (a thin trunk against the sky, a repeated bark
    pattern, an error of the estimated pose) lands at another depth from another baseline; a
    surface does not."""
    with np.errstate(invalid="ignore", divide="ignore"):
        ok = np.isfinite(z1) & np.isfinite(z2) & (np.abs(z1 / z2 - 1.0) <= tol)
    return np.where(ok, z1, np.nan).astype(np.float32)


def _grey(img: NDArray[np.uint8]) -> F32:
    g = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY) if img.ndim == 3 else img
    return np.asarray(g, dtype=np.float32)


def motion_depth_at_work_size(cur: U8, prev: U8, k: F64, r: F64, t: F64, params: SweepParams,
                              work_width_px: int) -> F32:
    """:func:`plane_sweep_depth` on images shrunk by an integer factor to about
    ``work_width_px`` wide (its cost grows with the pixels; 320x240 frames are swept at
    160x120), the depth brought back to the frame's size (nearest, NaN kept)."""
    h, w = cur.shape[:2]
    f = max(1, int(round(w / max(work_width_px, 1))))
    if f == 1:
        return plane_sweep_depth(cur, prev, k, r, t, params)
    ws, hs = w // f, h // f
    ks = k.copy()
    ks[:2] /= f
    ks[0, 2] = (k[0, 2] + 0.5) / f - 0.5  # pixel centres
    ks[1, 2] = (k[1, 2] + 0.5) / f - 0.5
    c_small = np.asarray(cv2.resize(cur, (ws, hs), interpolation=cv2.INTER_AREA), dtype=np.uint8)
    p_small = np.asarray(cv2.resize(prev, (ws, hs), interpolation=cv2.INTER_AREA), dtype=np.uint8)
    small = plane_sweep_depth(c_small, p_small, ks, r, t, params)
    return np.asarray(cv2.resize(small, (w, h), interpolation=cv2.INTER_NEAREST), dtype=np.float32)
