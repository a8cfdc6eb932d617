"""Decoder cost: the paper's f_t formulas next to measured FLOPs and milliseconds.

f_t^conv = CHW K^2 (2.5C + 1) + 3CHW                 (Fig. 2b, K = 3)
f_t^our  = CHW (2 K1^2 + 1.5 K^2 + 2.5C + 0.5) + 2CHW (Fig. 2c, K1 = 7, K = 3)

Measured FLOPs come from ``torch.utils.flop_counter.FlopCounterMode`` (it counts 2 FLOPs per
multiply-accumulate of convolutions and matrix products; element-wise ops - BN, ReLU, sigmoid,
the gate - are not counted, they are the small "+ 3CHW"-type terms).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import torch
from torch import nn
from torch.utils.flop_counter import FlopCounterMode

from avoidance.depthnet.model import ConvLayer, DepthNet, LWALayer


def ft_conv(c: int, h: int, w: int, k: int = 3) -> float:
    """The paper's f_t^conv."""
    return c * h * w * k * k * (2.5 * c + 1) + 3 * c * h * w


def ft_our(c: int, h: int, w: int, k1: int = 7, k: int = 3) -> float:
    """The paper's f_t^our."""
    return c * h * w * (2 * k1 * k1 + 1.5 * k * k + 2.5 * c + 0.5) + 2 * c * h * w


def count_flops(model: nn.Module, x: torch.Tensor) -> int:
    model.eval()
    with torch.inference_mode(), FlopCounterMode(display=False) as fc:
        model(x)
    return int(fc.get_total_flops())


def time_ms(model: nn.Module, x: torch.Tensor, reps: int = 30, warmup: int = 5) -> float:
    """Median wall milliseconds of one forward pass."""
    model.eval()
    ts: list[float] = []
    with torch.inference_mode():
        for _ in range(warmup):
            model(x)
        for _ in range(reps):
            t0 = time.perf_counter()
            model(x)
            ts.append(time.perf_counter() - t0)
    ts.sort()
    return 1000.0 * ts[len(ts) // 2]


@dataclass(frozen=True)
class LayerCost:
    channels: int
    height: int
    width: int
    paper_conv: float
    paper_our: float
    flops_conv: int
    flops_lwa: int
    ms_conv: float
    ms_lwa: float


def layer_costs(shapes: list[tuple[int, int, int]], batch: int = 2, seed: int = 0) -> list[LayerCost]:
    """One LWA and one conventional layer per (C, H, W): formulas, FLOPs (per image), ms (batch)."""
    torch.manual_seed(seed)
    out: list[LayerCost] = []
    for c, h, w in shapes:
        x1 = torch.randn(1, c, h, w)
        xb = torch.randn(batch, c, h, w)
        conv, lwa = ConvLayer(c), LWALayer(c)
        out.append(LayerCost(
            c, h, w, ft_conv(c, h, w), ft_our(c, h, w), count_flops(conv, x1), count_flops(lwa, x1),
            time_ms(conv, xb), time_ms(lwa, xb)))
    return out


def decoder_flops(model: DepthNet, height: int, width: int) -> tuple[int, int]:
    """(whole model, decoder layers only) FLOPs per image at height x width."""
    x = torch.rand(1, 3, height, width)
    total = count_flops(model, x)
    feats: list[torch.Tensor] = []
    hooks = [m.register_forward_pre_hook(lambda _m, a: feats.append(a[0])) for m in model.layers]
    with torch.inference_mode():
        model(x)
    for hk in hooks:
        hk.remove()
    dec = sum(count_flops(layer, f) for layer, f in zip(model.layers, feats, strict=True))
    return total, dec
