"""Depth accuracy metrics of the paper (eq. 7, Table II), on valid pixels only.

delta_k: fraction of valid pixels with max(d/d*, d*/d) < 1.25**k; AbsRel = mean |d - d*| / d*;
RMSE = sqrt(mean (d - d*)^2). Valid: ground truth finite and > 0 (the paper skips d* = 0),
optionally also <= max_depth_m. Predictions are clamped to >= min_pred_m so the ratio is defined.

For a data set, :func:`mean_metrics` averages the per-image metrics (the usual KITTI protocol;
the paper's "N is the total number of data" is ambiguous between per-image and per-pixel pooling).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class DepthMetrics:
    """Table II columns for one image or a data set (n_pixels: valid pixels counted)."""

    delta1: float
    delta2: float
    delta3: float
    abs_rel: float
    rmse_m: float
    n_pixels: int

    def as_dict(self) -> dict[str, float | int]:
        return asdict(self)


def valid_mask(gt_m: NDArray[np.floating], max_depth_m: float | None = None) -> NDArray[np.bool_]:
    """Pixels whose ground truth is usable: finite, > 0 and (optionally) <= max_depth_m."""
    m = np.isfinite(gt_m) & (gt_m > 0)
    if max_depth_m is not None:
        m &= gt_m <= max_depth_m
    return m


def depth_metrics(
    pred_m: NDArray[np.floating],
    gt_m: NDArray[np.floating],
    valid: NDArray[np.bool_] | None = None,
    max_depth_m: float | None = None,
    min_pred_m: float = 1e-3,
) -> DepthMetrics:
    """Metrics of one prediction against its ground truth (same shape)."""
    pred = np.asarray(pred_m, dtype=np.float64)
    gt = np.asarray(gt_m, dtype=np.float64)
    if pred.shape != gt.shape:
        raise ValueError(f"prediction shape {pred.shape} != ground-truth shape {gt.shape}")
    mask = valid_mask(gt, max_depth_m)
    if valid is not None:
        mask &= np.asarray(valid, dtype=bool)
    mask &= np.isfinite(pred)
    n = int(mask.sum())
    if n == 0:
        raise ValueError("no valid pixel: ground truth has no finite positive depth in the mask")
    p = np.maximum(pred[mask], min_pred_m)
    g = gt[mask]
    ratio = np.maximum(p / g, g / p)
    return DepthMetrics(
        delta1=float(np.mean(ratio < 1.25)),
        delta2=float(np.mean(ratio < 1.25**2)),
        delta3=float(np.mean(ratio < 1.25**3)),
        abs_rel=float(np.mean(np.abs(p - g) / g)),
        rmse_m=float(np.sqrt(np.mean((p - g) ** 2))),
        n_pixels=n,
    )


def mean_metrics(items: Iterable[DepthMetrics]) -> DepthMetrics:
    """Per-image average of metrics (n_pixels is the total)."""
    lst = list(items)
    if not lst:
        raise ValueError("mean_metrics needs at least one DepthMetrics")
    return DepthMetrics(
        delta1=float(np.mean([m.delta1 for m in lst])),
        delta2=float(np.mean([m.delta2 for m in lst])),
        delta3=float(np.mean([m.delta3 for m in lst])),
        abs_rel=float(np.mean([m.abs_rel for m in lst])),
        rmse_m=float(np.mean([m.rmse_m for m in lst])),
        n_pixels=int(sum(m.n_pixels for m in lst)),
    )


def median_baseline(gt_m: NDArray[np.floating], reference_m: float) -> NDArray[np.float32]:
    """The trivial baseline: a constant image at ``reference_m`` (e.g. the median depth)."""
    return np.full(np.shape(gt_m), reference_m, dtype=np.float32)
