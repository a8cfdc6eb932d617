"""Decoder cost: the paper's formulas and the measured FLOPs ratio."""

from __future__ import annotations

import torch

from avoidance.depthnet.model import ConvLayer, LWALayer
from depthtrain.cost import count_flops, ft_conv, ft_our


def test_paper_example_numbers() -> None:
    # the paper: with K1 = 7, C = 64, f_t^conv = CHW * 1452 and f_t^our = CHW * 274
    assert ft_conv(64, 1, 1) == 64 * 1452
    assert ft_our(64, 1, 1) == 64 * 274


def test_measured_lwa_is_several_times_cheaper() -> None:
    x = torch.randn(1, 64, 30, 40)
    conv, lwa = count_flops(ConvLayer(64), x), count_flops(LWALayer(64), x)
    # multiply-adds: 3x3 full conv 9*C*C*HW against (49 + 9 + C)*C*HW
    assert conv == 2 * 9 * 64 * 64 * 30 * 40
    assert lwa == 2 * (49 + 9 + 64) * 64 * 30 * 40
    assert conv / lwa > 4.0
