"""Table II metrics on hand-computed examples."""

from __future__ import annotations

import math

import numpy as np
import pytest

from avoidance.depthnet.metrics import depth_metrics, mean_metrics


def test_hand_computed() -> None:
    gt = np.array([[1.0, 2.0, 4.0, 1.8, 0.0]])
    pred = np.array([[1.0, 3.0, 1.0, 1.0, 99.0]])  # last pixel invalid (gt = 0)
    m = depth_metrics(pred, gt)
    # ratios 1, 1.5, 4, 1.8 against 1.25, 1.5625, 1.953125
    assert m.n_pixels == 4
    assert m.delta1 == pytest.approx(1 / 4)
    assert m.delta2 == pytest.approx(2 / 4)
    assert m.delta3 == pytest.approx(3 / 4)
    assert m.abs_rel == pytest.approx((0 + 0.5 + 0.75 + 0.8 / 1.8) / 4)
    assert m.rmse_m == pytest.approx(math.sqrt((0 + 1 + 9 + 0.64) / 4))


def test_perfect() -> None:
    gt = np.linspace(1, 50, 100).reshape(10, 10)
    m = depth_metrics(gt.copy(), gt)
    assert (m.delta1, m.abs_rel, m.rmse_m) == (1.0, 0.0, 0.0)


def test_max_depth_and_nan_excluded() -> None:
    gt = np.array([1.0, 100.0, np.nan, 2.0])
    pred = np.array([1.0, 1.0, 1.0, 2.0])
    m = depth_metrics(pred, gt, max_depth_m=50.0)
    assert m.n_pixels == 2 and m.abs_rel == 0.0


def test_no_valid_pixel_raises() -> None:
    with pytest.raises(ValueError, match="no valid pixel"):
        depth_metrics(np.ones(3), np.zeros(3))


def test_shape_mismatch_raises() -> None:
    with pytest.raises(ValueError, match="shape"):
        depth_metrics(np.ones(3), np.ones(4))


def test_mean_is_per_image() -> None:
    a = depth_metrics(np.array([1.0]), np.array([1.0]))
    b = depth_metrics(np.array([2.0, 2.0]), np.array([1.0, 1.0]))
    m = mean_metrics([a, b])
    assert m.abs_rel == pytest.approx(0.5) and m.n_pixels == 3
