"""Procedural textures (numpy, seeded) so that stereo matching has something to match.

Everything is generated at world-build time from the world seed; nothing is downloaded.
``low`` textures are near-uniform (the paper's textureless-wall case): contrast ~2 %.
"""

from __future__ import annotations

from typing import Literal

import cv2
import numpy as np
from numpy.typing import NDArray

U8 = NDArray[np.uint8]
TextureKind = Literal["bark", "ground", "wall", "cloth"]

_BASE_RGB: dict[str, tuple[float, float, float]] = {
    "bark": (0.40, 0.28, 0.18),
    "ground": (0.35, 0.45, 0.22),
    "wall": (0.62, 0.60, 0.56),
    "cloth": (0.20, 0.30, 0.60),
}


def value_noise(rng: np.random.Generator, size: int, octaves: int = 5, base_cells: int = 4) -> NDArray[np.float64]:
    """Multi-octave value noise in [0, 1], size×size, tileable (wraps at the edges)."""
    acc = np.zeros((size, size))
    amp, total = 1.0, 0.0
    cells = base_cells
    for _ in range(octaves):
        grid = rng.random((cells, cells))
        tiled = np.tile(grid, (3, 3))  # wrap so the texture tiles without a seam
        big = cv2.resize(tiled, (3 * size, 3 * size), interpolation=cv2.INTER_CUBIC)
        acc += amp * big[size : 2 * size, size : 2 * size]
        total += amp
        amp *= 0.55
        cells = min(cells * 2, size)
    acc /= total
    lo, hi = acc.min(), acc.max()
    return (acc - lo) / max(hi - lo, 1e-9)


def make_texture(kind: TextureKind, rng: np.random.Generator, size: int = 128, low_texture: bool = False) -> U8:
    """An RGB uint8 size×size texture of ``kind``."""
    base = np.array(_BASE_RGB[kind])
    n = value_noise(rng, size)
    if kind == "bark":
        streaks = cv2.resize(rng.random((1, size // 4)), (size, size), interpolation=cv2.INTER_LINEAR)
        n = 0.5 * n + 0.5 * streaks
    elif kind == "wall":
        blotch = (value_noise(rng, size, octaves=2, base_cells=8) > 0.6).astype(float)
        n = 0.7 * n + 0.3 * blotch
    elif kind == "ground":
        speck = (rng.random((size, size)) > 0.9).astype(float)
        n = 0.8 * n + 0.2 * speck
    contrast = 0.02 if low_texture else 0.9
    shade = 1.0 + contrast * (n - 0.5) * 2.0
    hue = rng.normal(0.0, 0.02 if low_texture else 0.06, 3)
    rgb = np.clip((base + hue)[None, None, :] * shade[:, :, None], 0.0, 1.0)
    return (rgb * 255.0 + 0.5).astype(np.uint8)
