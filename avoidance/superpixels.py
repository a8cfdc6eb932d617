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
        self.region_size = max(4, int(round(cfg.region_size_px * width / 320.0)))

    def segment(self, rgb: U8) -> tuple[I32, int]:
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


def group_percentiles(
    labels: I32, values: NDArray[np.floating], mask: NDArray[np.bool_], n_labels: int, qs: tuple[float, ...]
) -> tuple[NDArray[np.int64], list[NDArray[np.float64]]]:
    """Per-label count and percentiles (lower nearest rank) of ``values[mask]``, vectorised.

    Labels with no masked pixel get count 0 and NaN percentiles.
    """
    lab = labels[mask].astype(np.int64)
    val = values[mask].astype(np.float64)
    counts = np.bincount(lab, minlength=n_labels)
    order = np.lexsort((val, lab))
    sval = val[order]
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    out = []
    has = counts > 0
    for q in qs:
        idx = starts + np.floor(q * np.maximum(counts - 1, 0)).astype(np.int64)
        res = np.full(n_labels, np.nan)
        res[has] = sval[idx[has]]
        out.append(res)
    return counts, out
