"""Scale-invariant log loss of the paper, eq. 1 (after Eigen et al. 2014).

L = alpha * sqrt( (1/T) sum g_i^2 - (lambda/T^2) (sum g_i)^2 ),  g_i = log d^_i - log d_i,

over the T valid pixels of each image (alpha = 10, lambda = 0.85). Computed per image and
averaged over the batch (the paper does not say; per image keeps each image's own scale error
inside its own term). Images with no valid pixel contribute 0 and do not count in the mean.
Near zero the square root is replaced by the straight line through 0 and (eps, sqrt eps) so that the loss is
exactly 0 for a perfect prediction and its gradient stays finite.
"""

from __future__ import annotations

import torch
from torch import Tensor

ALPHA = 10.0
LAMBDA = 0.85


def silog_loss(
    pred_m: Tensor,
    target_m: Tensor,
    valid: Tensor | None = None,
    alpha: float = ALPHA,
    lam: float = LAMBDA,
    eps: float = 1e-8,
) -> Tensor:
    """Eq. 1 over valid pixels. pred_m, target_m: N x ... depths in metres (same shape).

    valid: boolean mask of the same shape; None -> target > 0 and finite. Pixels whose
    prediction is <= 0 are clamped to 1e-6 m before the log.
    """
    if pred_m.shape != target_m.shape:
        raise ValueError(f"pred shape {tuple(pred_m.shape)} != target shape {tuple(target_m.shape)}")
    mask = torch.isfinite(target_m) & (target_m > 0)
    if valid is not None:
        mask = mask & valid.to(torch.bool)
    n = pred_m.shape[0]
    m = mask.reshape(n, -1).to(pred_m.dtype)
    safe_target = torch.where(mask, target_m, torch.ones_like(target_m))
    g = (torch.log(pred_m.clamp_min(1e-6)) - torch.log(safe_target)).reshape(n, -1) * m
    t = m.sum(dim=1)
    has = t > 0
    t_safe = t.clamp_min(1.0)
    mean_g2 = (g * g).sum(dim=1) / t_safe
    mean_g = g.sum(dim=1) / t_safe
    var = (mean_g2 - lam * mean_g * mean_g).clamp_min(0.0)
    root = torch.where(var > eps, torch.sqrt(var.clamp_min(eps)), var / (eps**0.5))
    per_image = alpha * root * has.to(root.dtype)
    return per_image.sum() / has.sum().clamp_min(1).to(root.dtype)
