"""Synthetic textured planar scenes rendered through a rig calibration.

For the stack's own tests and benchmark (no dependency on vehicle/): exact rgb and z-depth
of fronto-parallel boxes, a far wall and an optional ground plane, each with a seeded
random texture sampled in world coordinates (so stereo sees consistent texture).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from avoidance.calibration import LEFT, RIGHT, RigCalibration, pixel_rays

U8 = NDArray[np.uint8]
F32 = NDArray[np.float32]


@dataclass(frozen=True)
class Panel:
    """A rectangle facing the vehicle at body-frame distance x_m (FLU), y in [y0, y1], z in [z0, z1]."""

    x_m: float
    y0_m: float
    y1_m: float
    z0_m: float
    z1_m: float


@dataclass(frozen=True)
class Scene:
    panels: list[Panel] = field(default_factory=list)
    far_wall_m: float | None = 25.0
    ground_z_m: float | None = None  # body-frame z of the ground (negative: below)
    texture_seed: int = 0
    texture_cell_m: float = 0.03


def _texture(seed: int) -> U8:
    rng = np.random.default_rng(seed)
    base = rng.integers(0, 256, (256, 256, 3), dtype=np.uint8)
    base = np.asarray(cv2.normalize(cv2.GaussianBlur(base, (0, 0), 1.0), None, 0, 255, cv2.NORM_MINMAX), dtype=np.uint8)
    coarse = cv2.resize(rng.integers(0, 256, (16, 16, 3), dtype=np.uint8), (256, 256), interpolation=cv2.INTER_CUBIC)
    return np.asarray(cv2.addWeighted(base, 0.6, coarse, 0.4, 0.0), dtype=np.uint8)


def render(scene: Scene, calib: RigCalibration) -> tuple[dict[int, U8], dict[int, F32]]:
    """(rgb, z-depth) keyed by camera id; misses (sky) are grey with depth +inf."""
    w, h = calib.size
    rgbs: dict[int, U8] = {}
    depths: dict[int, F32] = {}
    textures = [_texture(scene.texture_seed + i) for i in range(len(scene.panels) + 2)]
    for cam_id in (LEFT, RIGHT):
        cam = calib.camera(cam_id)
        rays = pixel_rays(cam, w, h) @ cam.R_body_camera.T  # body FLU, unit camera-z
        o = cam.t_body_camera
        best = np.full((h, w), np.inf)
        uv = np.zeros((h, w, 2))
        tex_id = np.full((h, w), -1, dtype=np.int64)
        planes: list[tuple[int, float, tuple[float, float, float, float] | None]] = [
            (i, p.x_m, (p.y0_m, p.y1_m, p.z0_m, p.z1_m)) for i, p in enumerate(scene.panels)
        ]
        if scene.far_wall_m is not None:
            planes.append((len(scene.panels), scene.far_wall_m, None))
        for idx, x, rect in planes:
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (x - o[0]) / rays[..., 0]
            hy = o[1] + t * rays[..., 1]
            hz = o[2] + t * rays[..., 2]
            ok = (t > 0) & (t < best)
            if rect is not None:
                ok &= (hy >= rect[0]) & (hy <= rect[1]) & (hz >= rect[2]) & (hz <= rect[3])
            best = np.where(ok, t, best)
            uv[ok] = np.stack([hy[ok], hz[ok]], axis=-1)
            tex_id[ok] = idx
        if scene.ground_z_m is not None:
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (scene.ground_z_m - o[2]) / rays[..., 2]
            ok = (t > 0) & (t < best)
            best = np.where(ok, t, best)
            uv[ok] = np.stack([o[0] + t[ok] * rays[..., 0][ok], o[1] + t[ok] * rays[..., 1][ok]], axis=-1)
            tex_id[ok] = len(scene.panels) + 1
        img = np.full((h, w, 3), 170, dtype=np.uint8)
        for k, tex in enumerate(textures):
            m = tex_id == k
            if not m.any():
                continue
            cells = uv / scene.texture_cell_m
            mx = np.mod(cells[..., 0], 256.0).astype(np.float32)
            my = np.mod(cells[..., 1], 256.0).astype(np.float32)
            samp = cv2.remap(tex, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
            img[m] = samp[m]
        rgbs[cam_id] = img
        depths[cam_id] = best.astype(np.float32)
    return rgbs, depths
