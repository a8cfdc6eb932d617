"""The depth network run by ONNX Runtime instead of torch (``mono.backend: onnx``).

Same weights, same pre- and post-processing: :class:`OnnxDepthEstimator` is the torch
estimator with only the network call replaced, so the resize to the training resolution and
back is torch's, bit for bit, and only the network's arithmetic differs (float32 both ways;
measured against torch in docs/benchmarks.md, tested in tests/unit/avoidance).

Export. The network is exported with torch's TorchScript-based ONNX exporter at one input size
(height and width fixed, the batch dynamic), opset 17. That exporter cannot express the PPM
head's ``adaptive_avg_pool2d`` when the pooled size does not divide the feature map (3 x 5
features at 160x120 pooled to 2 x 2 and 6 x 6), so for the export the pooling is written as
what it is, a fixed linear map: ``P_h @ x @ P_w^T`` with ``P[i, j] = 1/len(bin i)`` over
PyTorch's bins ``[floor(i*n/s), ceil((i+1)*n/s))``. The model file is made at stack start,
without the network, and cached under a key of the weights' sha256, the input size, the torch
version and :data:`EXPORT_VERSION`; a changed weights file or exporter gives a new file.

Determinism: ONNX Runtime runs sequentially with a fixed number of intra-op threads (the
stack's ``mono.cnn_threads``), no thread spinning; the same input gives the same bytes.
"""

from __future__ import annotations

import copy
import io
import os
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch
import torch.nn.functional as F
from numpy.typing import NDArray
from torch import Tensor, nn

from avoidance.depthnet.estimator import CnnDepthEstimator
from avoidance.depthnet.model import DepthNet, PPMHead
from avoidance.depthnet.ort_runtime import (
    EXPORT_VERSION,
    INPUT_NAME,
    OPSET,
    OUTPUT_NAME,
    OnnxBackendError,
    cache_path_of,
    default_cache_dir,
    make_session,
    ort,
    weights_sha256,
)

__all__ = [
    "EXPORT_VERSION", "INPUT_NAME", "OPSET", "OUTPUT_NAME", "OnnxBackendError", "OnnxDepthEstimator",
    "cache_path", "cached_onnx", "default_cache_dir", "export_onnx", "exportable", "make_session",
    "pool_matrix",
]


def pool_matrix(n: int, s: int) -> Tensor:
    """s x n matrix of ``adaptive_avg_pool1d`` from n to s: row i averages PyTorch's bin
    ``[floor(i*n/s), ceil((i+1)*n/s))``."""
    p = torch.zeros(s, n, dtype=torch.float32)
    for i in range(s):
        a, b = (i * n) // s, -((-(i + 1) * n) // s)
        p[i, a:b] = 1.0 / (b - a)
    return p


class _ExportPPM(nn.Module):
    """PPMHead with its adaptive pooling as fixed matrices for one feature size (export only);
    the convolutions are the original module's."""

    def __init__(self, ppm: PPMHead, h: int, w: int) -> None:
        super().__init__()
        self.ppm = ppm
        self.ph = [pool_matrix(h, s) for s in ppm.scales]
        self.pw_t = [pool_matrix(w, s).t().contiguous() for s in ppm.scales]

    def forward(self, x: Tensor) -> Tensor:
        size = x.shape[-2:]
        outs = [self.ppm.proj(x)]
        for ph, pw_t, br in zip(self.ph, self.pw_t, self.ppm.branches, strict=True):
            y = br(torch.matmul(ph, torch.matmul(x, pw_t)))
            outs.append(F.interpolate(y, size=size, mode="bilinear", align_corners=False))
        return cast(Tensor, self.ppm.fuse(torch.cat(outs, dim=1)))


def exportable(model: DepthNet, width: int, height: int) -> DepthNet:
    """A copy of ``model`` (float32, eval) whose PPM pooling is fixed for ``width`` x ``height``
    inputs; the same function as ``model`` up to float rounding."""
    m = copy.deepcopy(model).float().eval().to(memory_format=torch.contiguous_format)  # type: ignore[call-overload]
    with torch.no_grad():
        f4 = m.encoder(torch.zeros(1, 3, height, width))[3]
    m.ppm = _ExportPPM(m.ppm, int(f4.shape[-2]), int(f4.shape[-1]))
    return cast(DepthNet, m)


def export_onnx(model: DepthNet, width: int, height: int) -> bytes:
    """The ONNX model of ``model`` for N x 3 x ``height`` x ``width`` inputs (N dynamic)."""
    try:
        import onnx  # noqa: F401  (the exporter needs it; say so here rather than deep inside)
    except ImportError as exc:
        raise OnnxBackendError(
            f"mono.backend=onnx: exporting the network needs the 'onnx' package ({exc}); "
            "install the project's dependencies: pip install -c constraints.txt -e ."
        ) from exc
    m = exportable(model, width, height)
    buf = io.BytesIO()
    # torch calls this exporter deprecated (its successor, torch.export-based, needs onnxscript,
    # which the project does not install); torch is pinned, the cache key names its version, and
    # the tests export, so a torch that drops it fails there first
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(
            m, (torch.zeros(2, 3, height, width),), cast(Any, buf),  # a file object works too
            input_names=[INPUT_NAME], output_names=[OUTPUT_NAME],
            dynamic_axes={INPUT_NAME: {0: "n"}, OUTPUT_NAME: {0: "n"}},
            opset_version=OPSET, do_constant_folding=True, dynamo=False,
        )
    return buf.getvalue()


def cache_path(weights_path: Path, width: int, height: int, cache_dir: Path) -> Path:
    """Where the model of these weights at this size is cached; the name carries the weights'
    sha256 and a key of everything else the export depends on
    (:func:`avoidance.depthnet.ort_runtime.cache_path_of`)."""
    return cache_path_of(weights_sha256(weights_path), width, height, cache_dir)


def cached_onnx(model: DepthNet, weights_path: Path, width: int, height: int, cache_dir: Path) -> Path:
    """The cached model file, exported now if it is not there (written atomically, so two
    stacks starting together both end with the same complete file)."""
    path = cache_path(weights_path, width, height, cache_dir)
    if path.is_file():
        return path
    data = export_onnx(model, width, height)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
        tmp.write_bytes(data)
        tmp.replace(path)
    except OSError as exc:
        raise OnnxBackendError(f"mono.backend=onnx: cannot write the model cache {path}: {exc}") from exc
    return path


class _OrtNetwork:
    """Stands in for the torch network inside :class:`CnnDepthEstimator`: N x 3 x H x W float
    tensor in, N x 1 x H x W depth out, one session per input size."""

    def __init__(self, session_for: Callable[[int, int], Any]) -> None:
        self._session_for = session_for
        self._sessions: dict[tuple[int, int], Any] = {}

    def session(self, width: int, height: int) -> Any:
        if (width, height) not in self._sessions:
            self._sessions[(width, height)] = self._session_for(width, height)
        return self._sessions[(width, height)]

    def __call__(self, x: Tensor) -> Tensor:
        h, w = int(x.shape[-2]), int(x.shape[-1])
        arr: NDArray[np.float32] = np.ascontiguousarray(x.detach().cpu().numpy(), dtype=np.float32)
        out = self.session(w, h).run([OUTPUT_NAME], {INPUT_NAME: arr})[0]
        return torch.from_numpy(np.asarray(out, dtype=np.float32))


class OnnxDepthEstimator(CnnDepthEstimator):
    """:class:`CnnDepthEstimator` with the network run by ONNX Runtime (CPU)."""

    name = "cnn"
    backend = "onnx"

    def __init__(
        self,
        weights_path: str | Path | None = None,
        native: bool = False,
        threads: int = 1,
        cache_dir: Path | None = None,
    ) -> None:
        ort()  # fail before the export when onnxruntime is missing
        super().__init__(weights_path=weights_path, device="cpu", native=native)
        self.torch_model: DepthNet = self.model
        self.threads = threads
        self.cache_dir = cache_dir if cache_dir is not None else default_cache_dir()
        net = _OrtNetwork(self._session_for)
        if not native:  # the size every frame runs at: export (or load) it now, not on frame 1
            net.session(*self.train_size)
        self.model = cast(Any, net)

    def _session_for(self, width: int, height: int) -> Any:
        path = cached_onnx(self.torch_model, self.weights_path, width, height, self.cache_dir)
        return make_session(path, self.threads)
