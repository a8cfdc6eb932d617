"""SLIC superpixels for the refinement and the avoidance law.

Two backends, both measured (docs/bench-stack.md): OpenCV ximgproc SLICO
(``cv2.ximgproc.createSuperpixelSLIC``) and scikit-image ``slic``. SLICO is the default:
at 320x240 it is several times faster than scikit-image for the same number of segments,
and it needs no compactness tuning (SLICO adapts it per superpixel).
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from avoidance.config import SuperpixelConfig

I32 = NDArray[np.int32]
U8 = NDArray[np.uint8]


class Superpixels:
    """Segment an rgb image into labels 0..n-1 (int32 HxW)."""

    def __init__(self, cfg: SuperpixelConfig, width: int) -> None:
        self.cfg = cfg
        # region size is given at 320 px width; keep the superpixel count fixed across resolutions
        self.work_width = max(16, width // cfg.downscale)
        self.region_size = max(4, int(round(cfg.region_size_px * self.work_width / 320.0)))

    def segment(self, rgb: U8) -> tuple[I32, int]:
        """Labels on the WORK grid (the image downscaled by ``downscale``)."""
        h, w = rgb.shape[:2]
        if self.cfg.downscale > 1:
            rgb = np.asarray(
                cv2.resize(rgb, (self.work_width, max(1, h * self.work_width // w)), interpolation=cv2.INTER_AREA),
                dtype=np.uint8,
            )
        if self.cfg.backend == "opencv_slico":
            return self._opencv(rgb)
        return self._skimage(rgb)

    def _opencv(self, rgb: U8) -> tuple[I32, int]:
        lab = cv2.cvtColor(rgb, cv2.COLOR_RGB2LAB)
        sp = cv2.ximgproc.createSuperpixelSLIC(
            lab, algorithm=cv2.ximgproc.SLICO, region_size=self.region_size, ruler=self.cfg.compactness
        )
        sp.iterate(self.cfg.iterations)
        labels = sp.getLabels().astype(np.int32)
        return labels, int(sp.getNumberOfSuperpixels())

    def _skimage(self, rgb: U8) -> tuple[I32, int]:
        from skimage.segmentation import slic

        h, w = rgb.shape[:2]
        n = max(1, (h * w) // (self.region_size * self.region_size))
        labels = slic(
            rgb,
            n_segments=n,
            compactness=self.cfg.compactness,
            max_num_iter=self.cfg.iterations,
            start_label=0,
            enforce_connectivity=True,
        ).astype(np.int32)
        return labels, int(labels.max()) + 1


def to_grid(a: NDArray[np.floating], shape: tuple[int, int]) -> NDArray[np.float32]:
    """Nearest-neighbour resample of a per-pixel map onto the superpixel work grid."""
    if a.shape[:2] == shape:
        return np.asarray(a, dtype=np.float32)
    return np.asarray(cv2.resize(np.asarray(a, dtype=np.float32), (shape[1], shape[0]), interpolation=cv2.INTER_NEAREST))


def group_stats(
    labels: I32, values: NDArray[np.floating], mask: NDArray[np.bool_], n_labels: int
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Per-label (count, mean, std) of ``values[mask]`` with bincount (O(pixels)).

    Labels without a masked pixel get count 0 and NaN mean/std.
    """
    lab = labels[mask].astype(np.int64)
    val = values[mask].astype(np.float64)
    cnt = np.bincount(lab, minlength=n_labels).astype(np.float64)
    s1 = np.bincount(lab, weights=val, minlength=n_labels)
    s2 = np.bincount(lab, weights=val * val, minlength=n_labels)
    with np.errstate(all="ignore"):
        mean = np.where(cnt > 0, s1 / cnt, np.nan)
        var = np.where(cnt > 0, s2 / cnt - mean * mean, np.nan)
    return cnt, mean, np.sqrt(np.maximum(var, 0.0))
