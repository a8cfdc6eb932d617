"""ONNX Runtime as the CNN's backend: the same depth as torch within a stated tolerance on the
shipped fixture images, bitwise the same across runs and sessions, a deterministic export
cached by the weights' sha256, the pooling rewrite equal to adaptive_avg_pool2d, and a clear
error without onnxruntime."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
import torch.nn.functional as F
from hypothesis import given, settings
from hypothesis import strategies as st

from avoidance.config import MonoConfig
from avoidance.depthnet.checkpoint import default_weights_path
from avoidance.depthnet.estimator import CnnDepthEstimator
from avoidance.errors import MonoDepthError
from avoidance.mono import CnnMonoDepth, make_estimator

pytest.importorskip("onnxruntime")
from avoidance.depthnet import onnx_backend as ob  # noqa: E402

TINY = default_weights_path().parent / "tiny_test.npz"
#: torch and ONNX Runtime run the same float32 network with different kernels (summation
#: order): measured max 3e-5 m on depths up to 40 m (docs/benchmarks.md); this bounds it with
#: margin and is still far below anything the stack could notice (its depth bins are cm)
ATOL_M = 2e-4
RTOL = 1e-5


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("onnx-cache")


@pytest.fixture(scope="module")
def onnx_est(cache: Path) -> ob.OnnxDepthEstimator:
    torch.set_num_threads(1)
    return ob.OnnxDepthEstimator(threads=1, cache_dir=cache)


@pytest.fixture(scope="module")
def torch_est() -> CnnDepthEstimator:
    torch.set_num_threads(1)
    return CnnDepthEstimator()


@pytest.fixture(scope="module")
def pairs() -> list[list[np.ndarray]]:
    d = np.load(TINY)
    rgb = d["rgb"]
    return [[rgb[i], rgb[i + 1]] for i in range(0, len(rgb), 2)]


@pytest.mark.parametrize("width", [160, 320])
def test_onnx_depth_equals_torch_within_tolerance(
    onnx_est: ob.OnnxDepthEstimator, torch_est: CnnDepthEstimator, pairs: list[list[np.ndarray]], width: int
) -> None:
    height = width * 3 // 4
    for pair in pairs:
        imgs = [cv2.resize(im, (width, height), interpolation=cv2.INTER_LINEAR) for im in pair]
        got = onnx_est.estimate_batch(imgs)
        want = torch_est.estimate_batch(imgs)
        for g, w in zip(got, want, strict=True):
            assert g.shape == w.shape == (height, width) and g.dtype == np.float32
            np.testing.assert_allclose(g, w, rtol=RTOL, atol=ATOL_M)
            assert not np.array_equal(g, np.zeros_like(g))


def test_onnx_is_bitwise_deterministic_across_runs_and_sessions(
    onnx_est: ob.OnnxDepthEstimator, cache: Path, pairs: list[list[np.ndarray]]
) -> None:
    first = [onnx_est.estimate_batch(p) for p in pairs]
    again = [onnx_est.estimate_batch(p) for p in pairs]
    fresh = ob.OnnxDepthEstimator(threads=1, cache_dir=cache)  # a new session on the cached file
    other = [fresh.estimate_batch(p) for p in pairs]
    for a, b, c in zip(first, again, other, strict=True):
        for x, y, z in zip(a, b, c, strict=True):
            assert x.tobytes() == y.tobytes() == z.tobytes()


def test_one_camera_alone_gets_the_depth_it_gets_in_the_pair(
    onnx_est: ob.OnnxDepthEstimator, pairs: list[list[np.ndarray]]
) -> None:
    """A dropout leaves one image in the batch: the batch axis of the export is dynamic."""
    pair = pairs[0]
    both = onnx_est.estimate_batch(pair)
    left = onnx_est.estimate_batch(pair[:1])
    assert len(left) == 1
    np.testing.assert_allclose(left[0], both[0], rtol=RTOL, atol=ATOL_M)


def test_export_is_deterministic_and_cached_by_the_weights(
    torch_est: CnnDepthEstimator, tmp_path: Path
) -> None:
    a = ob.export_onnx(torch_est.model, 160, 120)
    b = ob.export_onnx(torch_est.model, 160, 120)
    assert a == b and len(a) > 1_000_000
    weights = default_weights_path()
    path = ob.cached_onnx(torch_est.model, weights, 160, 120, tmp_path)
    assert path.read_bytes() == a
    assert path.name.startswith("depthnet-") and "160x120" in path.name
    assert ob.cached_onnx(torch_est.model, weights, 160, 120, tmp_path) == path
    assert ob.cache_path(weights, 320, 240, tmp_path) != path
    changed = tmp_path / "w.pt"
    shutil.copyfile(weights, changed)
    with changed.open("ab") as f:
        f.write(b"\0")
    assert ob.cache_path(changed, 160, 120, tmp_path) != path  # other weights, other file


@settings(max_examples=60, deadline=None)
@given(n=st.integers(1, 40), s=st.integers(1, 8), data=st.data())
def test_pool_matrix_is_adaptive_average_pooling(n: int, s: int, data: st.DataObject) -> None:
    vals = data.draw(st.lists(st.floats(-100, 100, width=32), min_size=n, max_size=n))
    x = torch.tensor(vals, dtype=torch.float32).view(1, 1, n)
    want = F.adaptive_avg_pool1d(x, s).view(s)
    got = ob.pool_matrix(n, s) @ x.view(n)
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-4)


def test_exportable_model_computes_what_the_model_computes(torch_est: CnnDepthEstimator) -> None:
    x = torch.rand(2, 3, 120, 160, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        want = torch_est.model(x.contiguous(memory_format=torch.channels_last))
        got = ob.exportable(torch_est.model, 160, 120)(x)
    torch.testing.assert_close(got, want, rtol=RTOL, atol=ATOL_M)


def test_config_selects_the_backend(cache: Path) -> None:
    assert MonoConfig().backend == "torch"
    est = make_estimator(MonoConfig(estimator="cnn", backend="onnx", onnx_cache_dir=cache))
    assert isinstance(est, CnnMonoDepth) and est.backend == "onnx"
    with pytest.raises(ValueError, match="backend"):
        MonoConfig(estimator="cnn", backend="tflite")  # type: ignore[arg-type]


def test_without_onnxruntime_the_error_says_what_to_install(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setitem(sys.modules, "onnxruntime", None)  # import fails
    with pytest.raises(MonoDepthError, match=r"needs onnxruntime.*pip install -c constraints.txt -e \.") as e:
        CnnMonoDepth(threads=1, backend="onnx", onnx_cache_dir=tmp_path)
    assert "weights" not in str(e.value)  # not blamed on the weights
    assert not any(tmp_path.iterdir()), "nothing exported when the runtime is missing"


def test_the_stack_command_line_picks_the_backend() -> None:
    from avoidance.__main__ import apply_overrides, build_parser
    from avoidance.config import load_config

    base = load_config()
    assert base.mono.backend == "onnx"  # the flying config runs ONNX Runtime
    args = build_parser().parse_args(["--goal", "5,0", "--cnn-backend", "onnx"])
    assert apply_overrides(base, args).mono.backend == "onnx"
    assert apply_overrides(base, build_parser().parse_args(["--goal", "5,0"])).mono.backend == "onnx"
    args = build_parser().parse_args(["--goal", "5,0", "--cnn-backend", "torch"])
    assert apply_overrides(base, args).mono.backend == "torch"
    with pytest.raises(SystemExit):
        build_parser().parse_args(["--goal", "5,0", "--cnn-backend", "tflite"])
