"""Properties of the scale-invariant loss (eq. 1)."""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from avoidance.depthnet.loss import silog_loss


def _depth(seed: int, shape: tuple[int, ...] = (2, 1, 8, 10)) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return 0.5 + 30.0 * torch.rand(shape, generator=g)


def test_zero_for_perfect_prediction_and_finite_grad() -> None:
    d = _depth(0)
    p = d.clone().requires_grad_(True)
    loss = silog_loss(p, d)
    assert loss.item() == 0.0
    loss.backward()
    assert p.grad is not None and torch.all(torch.isfinite(p.grad))


def test_positive_for_wrong_prediction() -> None:
    assert silog_loss(_depth(1), _depth(2)).item() > 1.0


def test_hand_computed_value() -> None:
    # one image, two pixels: g = (log 2, 0) -> mean g^2 = (log 2)^2 / 2, mean g = log 2 / 2
    pred = torch.tensor([[2.0, 1.0]])
    gt = torch.tensor([[1.0, 1.0]])
    l2 = math.log(2.0)
    expected = 10.0 * math.sqrt(l2**2 / 2 - 0.85 * (l2 / 2) ** 2)
    assert silog_loss(pred, gt).item() == pytest.approx(expected, rel=1e-5)


@settings(max_examples=30, deadline=None)
@given(c=st.floats(0.05, 50.0), seed=st.integers(0, 1000))
def test_lambda_one_is_scale_invariant(c: float, seed: int) -> None:
    d, p = _depth(seed), _depth(seed + 1)
    a = silog_loss(p, d, lam=1.0).item()
    b = silog_loss(p * c, d, lam=1.0).item()
    assert b == pytest.approx(a, rel=1e-3, abs=1e-4)


def test_default_lambda_penalises_scale() -> None:
    d = _depth(3)
    assert silog_loss(2.0 * d, d).item() > 0.5


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), frac=st.floats(0.0, 1.0))
def test_finite_with_masked_pixels(seed: int, frac: float) -> None:
    g = torch.Generator().manual_seed(seed)
    d = _depth(seed)
    d[torch.rand(d.shape, generator=g) < frac] = 0.0  # invalid ground truth
    d[0, 0, 0, 0] = float("nan")
    p = _depth(seed + 7).requires_grad_(True)
    loss = silog_loss(p, d)
    assert torch.isfinite(loss)
    loss.backward()
    assert p.grad is not None and torch.all(torch.isfinite(p.grad))


def test_masked_pixels_are_ignored() -> None:
    d = _depth(4)
    p = d.clone()
    valid = torch.ones_like(d, dtype=torch.bool)
    valid[..., :4] = False
    p[..., :4] = 1000.0  # garbage only where masked out
    assert silog_loss(p, d, valid).item() == 0.0
    assert silog_loss(p, d).item() > 0.0
