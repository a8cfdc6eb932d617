"""The torch-free ONNX Runtime path (avoidance/depthnet/ort_runtime.py): byte for byte the
torch-preprocessed ONNX estimator's depth at every supported size (the resizes are numpy's,
avoidance/depthnet/resize.py), torch not imported on a warm cache, a cold cache filled (model
and sidecar), ``native=True`` through the torch side, and a stale sidecar ignored."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("onnxruntime")
from avoidance.depthnet import onnx_backend as ob  # noqa: E402
from avoidance.depthnet import ort_runtime as rt  # noqa: E402
from avoidance.depthnet.inputs import default_weights_path  # noqa: E402

TINY = default_weights_path().parent / "tiny_test.npz"
REPO = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("ort-cache")


@pytest.fixture(scope="module")
def images() -> list[np.ndarray]:
    return [np.asarray(im) for im in np.load(TINY)["rgb"]]


def test_cold_then_warm_cache_gives_the_onnx_estimators_bytes(cache: Path, images: list[np.ndarray]) -> None:
    cold = rt.OrtDepthEstimator(threads=1, cache_dir=cache)
    assert cold.torch_loaded and cold.train_size == (160, 120)  # cold: torch exported
    wsha = rt.weights_sha256(default_weights_path())
    assert rt.read_meta(wsha, cache) == (160, 120)
    assert rt.cache_path_of(wsha, 160, 120, cache).is_file()
    warm = rt.OrtDepthEstimator(threads=1, cache_dir=cache)
    assert not warm.torch_loaded
    ref = ob.OnnxDepthEstimator(threads=1, cache_dir=cache)
    small = [im for im in images if im.shape[:2] == (120, 160)]
    assert len(small) >= 2
    for i in range(0, len(small) - 1, 2):
        pair = small[i:i + 2]
        want = ref.estimate_batch(pair)
        for got in (warm.estimate_batch(pair), cold.estimate_batch(pair)):
            assert all(g.dtype == np.float32 and np.array_equal(g, w) for g, w in zip(got, want, strict=True))
    assert not warm.torch_loaded  # the training size never needs torch


def _bigger(images: list[np.ndarray], w: int, h: int) -> list[np.ndarray]:
    return [cv2.resize(im, (w, h), interpolation=cv2.INTER_CUBIC) for im in images]


@pytest.mark.parametrize("size", [(320, 240), (640, 480)])
def test_other_sizes_are_torch_free_with_the_same_bytes(
    cache: Path, images: list[np.ndarray], size: tuple[int, int]
) -> None:
    warm = rt.OrtDepthEstimator(threads=1, cache_dir=cache)
    ref = ob.OnnxDepthEstimator(threads=1, cache_dir=cache)  # torch's resizes around the same model
    rng = np.random.default_rng(size[0])
    batches = [_bigger(images[i:i + 2], *size) for i in range(0, len(images) - 1, 2)]
    batches += [[rng.integers(0, 256, (size[1], size[0], 3), dtype=np.uint8)] for _ in range(2)]
    batches += [_bigger(images[:1], *size)]  # a batch of one
    for batch in batches:
        want = ref.estimate_batch(batch)
        got = warm.estimate_batch(batch)
        assert [g.shape for g in got] == [(size[1], size[0])] * len(batch)
        for g, w in zip(got, want, strict=True):
            assert g.dtype == np.float32 and g.flags.c_contiguous
            assert np.array_equal(g.view(np.uint32), w.view(np.uint32))
    assert not warm.torch_loaded  # the resizes are numpy's now
    # the same size again (its work arrays reused) and another in between: the same bytes
    first = warm.estimate_batch(batches[0])
    warm.estimate_batch(images[:2])
    again = warm.estimate_batch(batches[0])
    assert all(np.array_equal(a, b) for a, b in zip(first, again, strict=True))
    assert not any(np.shares_memory(a, b) for a, b in zip(first, again, strict=True))


def test_native_still_goes_through_torch(cache: Path) -> None:
    est = rt.OrtDepthEstimator(native=True, threads=1, cache_dir=cache)
    assert est.torch_loaded


def test_a_stale_or_broken_sidecar_is_not_trusted(tmp_path: Path, cache: Path) -> None:
    wsha = rt.weights_sha256(default_weights_path())
    other = "0" * 64
    rt.write_meta(other, tmp_path, (320, 240))
    bad = rt.meta_path_of(wsha, tmp_path)
    bad.write_text(json.dumps({"weights_sha256": other, "train_width": 320, "train_height": 240}))
    assert rt.read_meta(wsha, tmp_path) is None
    bad.write_text("{not json")
    assert rt.read_meta(wsha, tmp_path) is None


@pytest.mark.parametrize("size", [(160, 120), (320, 240), (640, 480)])
def test_the_stack_on_a_warm_cache_never_imports_torch(cache: Path, size: tuple[int, int]) -> None:
    rt.OrtDepthEstimator(threads=1, cache_dir=cache)  # warm it
    w, h = size
    code = (
        "import sys, numpy as np\n"
        "from avoidance.config import MonoConfig\n"
        "from avoidance.mono import make_estimator\n"
        "import avoidance.app, avoidance.pipeline\n"
        f"est = make_estimator(MonoConfig(estimator='cnn', backend='onnx', onnx_cache_dir={str(cache)!r}))\n"
        f"d = est.estimate({{0: np.zeros(({h}, {w}, 3), np.uint8), 1: np.full(({h}, {w}, 3), 90, np.uint8)}}, None)\n"
        f"assert d[0].shape == ({h}, {w})\n"
        "print('torch' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "False"


def test_unreadable_weights_are_named(tmp_path: Path) -> None:
    from avoidance.depthnet.errors import WeightsError

    with pytest.raises(WeightsError, match="nope.pt"):
        rt.OrtDepthEstimator(weights_path=tmp_path / "nope.pt", threads=1, cache_dir=tmp_path)


@settings(max_examples=60, deadline=None)
@given(n=st.integers(1, 3), h=st.integers(1, 9), w=st.integers(1, 9), data=st.data())
def test_numpy_input_is_torchs_byte_for_byte(n: int, h: int, w: int, data: st.DataObject) -> None:
    import torch

    raw = data.draw(st.binary(min_size=n * h * w * 3, max_size=n * h * w * 3))
    ims = list(np.frombuffer(raw, dtype=np.uint8).reshape(n, h, w, 3))
    want = torch.from_numpy(np.stack(ims)).permute(0, 3, 1, 2).float().div_(255.0).numpy()
    got = rt.to_network_input(ims)
    assert got.dtype == np.float32 and got.flags.c_contiguous
    assert np.array_equal(got.view(np.uint32), np.ascontiguousarray(want).view(np.uint32))
