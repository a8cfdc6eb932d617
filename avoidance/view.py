"""The stack's view of one frame, sent to whoever asked for it (the harness, when it records).

Per camera, downsampled to at most ``VIEW_WIDTH_PX`` columns (every k-th pixel, so a frame
costs two small bincounts and a few strided copies, and only when asked):

- refined depth (metres; what the command law used);
- superpixel weights: each pixel carries its superpixel's mass times horizontal weight
  from eqs. (4)-(5), D·W_h (``avoidance.command.mass_and_weight``): near, central
  superpixels weigh most; with the altitude known, the ground counts as far, as in the
  paper's law (``avoidance.command.superpixel_set``). Where the frame had no superpixels
  (the corridor law without stereo) each pixel of the downsampled depth counts as its own
  superpixel.

The scalars of the frame (p_coll, δ, ψ_t) go over MAVLink as NAMED_VALUE_FLOAT, as always.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from avoidance.calibration import RigCalibration, body_bearings, body_drop_per_depth
from avoidance.camera import wire
from avoidance.command import SuperpixelSet, mass_and_weight, superpixel_set
from avoidance.config import AvoidConfig
from avoidance.pipeline import Perception
from avoidance.superpixels import to_grid

F32 = NDArray[np.float32]

VIEW_WIDTH_PX = 80


class ViewMaker:
    """Builds the view images of a frame; caches the bearings per resolution."""

    def __init__(self, calib: RigCalibration, avoid: AvoidConfig) -> None:
        self.calib = calib
        self.avoid = avoid
        self._bearings: dict[tuple[int, int, int], tuple[F32, F32, float]] = {}

    def _u(self, cam: int, shape: tuple[int, int], full: tuple[int, int]) -> tuple[F32, F32, float]:
        """(bearing u, drop per metre of depth, hfov rad) of camera ``cam`` on a grid."""
        key = (cam, *shape)
        if key not in self._bearings:
            h, w = full
            c = self.calib if (w, h) == self.calib.size else self.calib.scaled(w, h)
            u, _v = body_bearings(c.camera(cam), w, h)
            drop = body_drop_per_depth(c.camera(cam), w, h)
            self._bearings[key] = (to_grid(u, shape), to_grid(drop, shape), math.radians(c.camera(cam).hfov_deg))
        return self._bearings[key]

    def images(self, per: Perception, altitude_m: float | None = None) -> list[tuple[int, int, F32]]:
        """(camera id, wire.VIEW_DEPTH | wire.VIEW_WEIGHTS, H×W float32) for each camera;
        ``altitude_m`` (body above the ground) turns the ground rule on."""
        out: list[tuple[int, int, F32]] = []
        for cam, depth in sorted(per.refined_m.items()):
            full = (int(depth.shape[0]), int(depth.shape[1]))
            k = max(1, math.ceil(full[1] / VIEW_WIDTH_PX))
            d = np.ascontiguousarray(depth[::k, ::k], dtype=np.float32)
            shape = (int(d.shape[0]), int(d.shape[1]))
            out.append((cam, wire.VIEW_DEPTH, d))
            out.append((cam, wire.VIEW_WEIGHTS, self._weights(cam, per, d, shape, full, altitude_m)))
        return out

    def _max_drop(self, cam: int, altitude_m: float | None) -> float | None:
        """As the pipeline's ground rule: the camera's height above the ground less the margin."""
        if altitude_m is None or not math.isfinite(altitude_m) or self.avoid.ground_margin_m <= 0:
            return None
        return altitude_m + float(self.calib.camera(cam).t_body_camera[2]) - self.avoid.ground_margin_m

    def _weights(
        self, cam: int, per: Perception, d: F32, shape: tuple[int, int], full: tuple[int, int], altitude_m: float | None
    ) -> F32:
        u, drop, hfov = self._u(cam, shape, full)
        max_d = self.avoid.max_depth_m
        max_drop = self._max_drop(cam, altitude_m)
        if cam in per.labels:
            lab, n = per.labels[cam]
            grid = (int(lab.shape[0]), int(lab.shape[1]))
            ug, dropg, _ = self._u(cam, grid, full)
            sp = superpixel_set(lab, n, per.refined_m[cam], ug, ug, max_d, dropg, max_drop)
            mass, w_h = mass_and_weight(sp, self.avoid, hfov)
            per_label = np.zeros(n, dtype=np.float64)
            per_label[np.bincount(lab.ravel(), minlength=n) > 0] = mass * w_h
            return to_grid(per_label[lab].astype(np.float32), shape)
        dd = np.where(np.isfinite(d) & (d > 0), np.minimum(d, max_d), max_d).astype(np.float64).ravel()
        if max_drop is not None:
            dd = np.where(dd * drop.ravel() > max_drop, max_d, dd)
        sp = SuperpixelSet(dd, np.ones(dd.size), u.ravel().astype(np.float64), np.zeros(dd.size), int(dd.size))
        mass, w_h = mass_and_weight(sp, self.avoid, hfov)
        return (mass * w_h).reshape(shape).astype(np.float32)
