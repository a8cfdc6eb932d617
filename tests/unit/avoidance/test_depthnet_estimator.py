"""The shipped weights: load, shapes/dtypes at the rig resolutions, and beat the median baseline."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from avoidance.depthnet.checkpoint import default_weights_path
from avoidance.depthnet.errors import InputImageError, WeightsError
from avoidance.depthnet.estimator import CnnDepthEstimator
from avoidance.depthnet.metrics import depth_metrics, mean_metrics

TINY = default_weights_path().parent / "tiny_test.npz"
MAX_DEPTH_M = 40.0


@pytest.fixture(scope="module")
def est() -> CnnDepthEstimator:
    return CnnDepthEstimator()


def test_default_weights_are_shipped_and_small() -> None:
    path = default_weights_path()
    assert path.is_file(), f"shipped weights missing: {path}"
    assert path.stat().st_size < 5_000_000
    assert TINY.is_file() and TINY.stat().st_size < 1_000_000


@pytest.mark.parametrize(("w", "h"), [(160, 120), (320, 240), (640, 480)])
@pytest.mark.parametrize("native", [False, True])
def test_shapes_and_dtypes(est: CnnDepthEstimator, w: int, h: int, native: bool) -> None:
    rng = np.random.default_rng(0)
    imgs = [rng.integers(0, 256, (h, w, 3), dtype=np.uint8) for _ in range(2)]
    e = est if not native else CnnDepthEstimator(native=True)
    out = e.estimate_batch(imgs)
    assert len(out) == 2
    for d in out:
        assert d.shape == (h, w) and d.dtype == np.float32
        assert np.all(np.isfinite(d)) and np.all(d > 0)


def test_mono_interface_keys(est: CnnDepthEstimator) -> None:
    rng = np.random.default_rng(1)
    rgb = {1: rng.integers(0, 256, (120, 160, 3), dtype=np.uint8)}
    out = est.estimate(rgb, None)
    assert list(out) == [1] and out[1].shape == (120, 160)


def test_batch_equals_single(est: CnnDepthEstimator) -> None:
    rng = np.random.default_rng(2)
    a, b = (rng.integers(0, 256, (120, 160, 3), dtype=np.uint8) for _ in range(2))
    both = est.estimate_batch([a, b])
    np.testing.assert_allclose(both[1], est.estimate_batch([b])[0], rtol=1e-4, atol=1e-4)


def test_bad_inputs_are_named(est: CnnDepthEstimator, tmp_path: Path) -> None:
    with pytest.raises(InputImageError, match="uint8"):
        est.estimate_batch([np.zeros((120, 160, 3), np.float32)])  # type: ignore[list-item]
    with pytest.raises(InputImageError, match="share a size"):
        est.estimate_batch([np.zeros((120, 160, 3), np.uint8), np.zeros((240, 320, 3), np.uint8)])
    with pytest.raises(InputImageError, match="unsupported resolution 100x50"):
        est.estimate_batch([np.zeros((50, 100, 3), np.uint8)])
    with pytest.raises(WeightsError, match="not found"):
        CnnDepthEstimator(tmp_path / "none.pt")
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(WeightsError, match="bad.pt"):
        CnnDepthEstimator(tmp_path / "bad.pt")


def test_shipped_weights_beat_median_baseline(est: CnnDepthEstimator) -> None:
    with np.load(TINY) as z:
        rgb, depth = z["rgb"], z["depth"]
    ours, med = [], []
    for i in range(0, len(rgb), 2):
        preds = est.estimate_batch([rgb[i], rgb[i + 1]])
        for p, g in zip(preds, depth[i:i + 2], strict=True):
            v = g[(g > 0) & (g <= MAX_DEPTH_M)]
            ours.append(depth_metrics(p, g, max_depth_m=MAX_DEPTH_M))
            med.append(depth_metrics(np.full_like(g, np.median(v)), g, max_depth_m=MAX_DEPTH_M))
    o, m = mean_metrics(ours), mean_metrics(med)
    assert o.delta1 > m.delta1
    assert o.abs_rel < m.abs_rel
