"""The ONNX Runtime backend without torch at run time, once the network's export is cached.

``mono.backend: onnx`` used to import torch in every stack process: the estimator it wraps does
the pre- and post-processing with torch, and the export needs it. Importing torch is most of a
stack's start-up (about 1.5 s of CPU of about 3 s on this project's 2-core machine; docs/
benchmarks.md), paid at every flight of a campaign. :class:`OrtDepthEstimator` does the
processing in numpy and calls the cached ONNX model; the result equals
:class:`avoidance.depthnet.onnx_backend.OnnxDepthEstimator`'s byte for byte
(tests/unit/avoidance/test_depthnet_ort_runtime.py):

- at the network's training resolution (the checkpoint's ``train_width`` x ``train_height``,
  160x120 for the shipped weights) there is no resize, so the only processing is uint8 ->
  float32 / 255 and the layout change, which numpy does bit for bit as torch does (float32
  division by an exact 255 is correctly rounded either way);
- at the other supported sizes (320x240, 640x480) the image is resized to the training size
  and the depth back with :mod:`avoidance.depthnet.resize`, torch's antialiased and plain
  bilinear CPU kernels replicated in numpy, roundings and fused multiply-adds included
  (tests/unit/avoidance/test_depthnet_resize.py compares them with the installed torch).

Torch is imported only when needed: on a cold cache (to export the model and write the sidecar
file that carries the checkpoint's training size), and with ``native=True`` (the network run at
the input size, one export per size); both go through ``OnnxDepthEstimator``.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import os
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from avoidance.depthnet.errors import DepthNetError
from avoidance.depthnet.inputs import BatchDepthEstimator, check_batch, default_weights_path
from avoidance.depthnet.resize import Scratch, resize_images, upsample_bilinear

#: bump when the export changes in a way the cache key does not see
EXPORT_VERSION = 1
OPSET = 17
INPUT_NAME = "rgb01"
OUTPUT_NAME = "depth_m"


class OnnxBackendError(DepthNetError):
    """ONNX Runtime is missing, or the network could not be exported or loaded."""


def default_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/wide-stereo-hil/depthnet-onnx`` (``~/.cache`` when unset)."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "wide-stereo-hil" / "depthnet-onnx"


def _torch_version() -> str:
    try:
        return importlib.metadata.version("torch")
    except importlib.metadata.PackageNotFoundError:
        return "none"


def weights_sha256(weights_path: Path) -> str:
    return hashlib.sha256(Path(weights_path).read_bytes()).hexdigest()


def cache_path_of(wsha: str, width: int, height: int, cache_dir: Path) -> Path:
    """Where the model of the weights with sha256 ``wsha`` at this size is cached; the name
    carries the weights' sha256 and a key of everything else the export depends on (the
    exporter's torch version read from the installed package, without importing it)."""
    key = hashlib.sha256(
        f"{wsha} {width}x{height} opset{OPSET} torch{_torch_version()} v{EXPORT_VERSION}".encode()
    ).hexdigest()
    return cache_dir / f"depthnet-{wsha[:16]}-{width}x{height}-{key[:12]}.onnx"


def meta_path_of(wsha: str, cache_dir: Path) -> Path:
    """The sidecar of a weights file: its checkpoint's training size, so that a warm start
    needs neither torch nor the checkpoint."""
    return cache_dir / f"depthnet-{wsha[:16]}-v{EXPORT_VERSION}.json"


def write_meta(wsha: str, cache_dir: Path, train_size: tuple[int, int]) -> Path:
    path = meta_path_of(wsha, cache_dir)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps({"weights_sha256": wsha, "train_width": train_size[0],
                                   "train_height": train_size[1]}))
        tmp.replace(path)
    except OSError as exc:
        raise OnnxBackendError(f"mono.backend=onnx: cannot write the model cache {path}: {exc}") from exc
    return path


def read_meta(wsha: str, cache_dir: Path) -> tuple[int, int] | None:
    """The training size of the sidecar, or None when it is missing or not for these weights."""
    path = meta_path_of(wsha, cache_dir)
    try:
        d = json.loads(path.read_text())
        if d.get("weights_sha256") != wsha:
            return None
        return int(d["train_width"]), int(d["train_height"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def ort() -> Any:
    try:
        import onnxruntime
    except ImportError as exc:
        raise OnnxBackendError(
            f"mono.backend=onnx needs onnxruntime ({exc}); install the project's dependencies: "
            "pip install -c constraints.txt -e ., or use mono.backend: torch"
        ) from exc
    return onnxruntime


def make_session(path: Path, threads: int) -> Any:
    """An ONNX Runtime CPU session: sequential, ``threads`` intra-op threads, no spinning."""
    rt = ort()
    so = rt.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    so.execution_mode = rt.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = rt.GraphOptimizationLevel.ORT_ENABLE_ALL
    so.use_deterministic_compute = True
    so.add_session_config_entry("session.intra_op.allow_spinning", "0")
    try:
        return rt.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own, unrelated exception types
        raise OnnxBackendError(f"mono.backend=onnx: cannot load {path}: {exc}") from exc


def to_network_input(
    images: Sequence[NDArray[np.uint8]], size: tuple[int, int] | None = None,
    scratch: Scratch | None = None,
) -> NDArray[np.float32]:
    """N x 3 x H x W float32 in [0, 1] of RGB H x W x 3 uint8 images: what the torch estimator
    computes (``permute(0, 3, 1, 2).float().div_(255.0)``, then for another ``size`` (width,
    height) its antialiased bilinear resize), byte for byte. A resized result may be one of
    ``scratch``'s arrays (valid until its next use)."""
    stacked = np.stack(images)
    if size is not None and (stacked.shape[2], stacked.shape[1]) != size:
        return resize_images(stacked, *size, scratch=scratch)
    x = stacked.transpose(0, 3, 1, 2).astype(np.float32)
    x /= np.float32(255.0)
    return np.ascontiguousarray(x)


class OrtDepthEstimator(BatchDepthEstimator):
    """The depth network run by ONNX Runtime, torch-free on a warm cache at every supported
    size; a cold cache and ``native=True`` go through
    :class:`avoidance.depthnet.onnx_backend.OnnxDepthEstimator` (made on first need)."""

    name = "cnn"
    backend = "onnx"

    def __init__(
        self,
        weights_path: str | Path | None = None,
        native: bool = False,
        threads: int = 1,
        cache_dir: Path | None = None,
    ) -> None:
        ort()  # fail before any export when onnxruntime is missing
        self.weights_path = Path(weights_path) if weights_path is not None else default_weights_path()
        self.native = native
        self.threads = threads
        self.cache_dir = cache_dir if cache_dir is not None else default_cache_dir()
        self._slow: Any = None
        self._session: Any = None
        self._scratch = Scratch()  # the resizes' work arrays, reused frame after frame
        self._lock = threading.Lock()  # ... so one batch at a time
        try:
            wsha = weights_sha256(self.weights_path)
        except OSError as exc:
            from avoidance.depthnet.errors import WeightsError

            raise WeightsError(f"cannot read weights {self.weights_path}: {exc}") from exc
        size = None if native else read_meta(wsha, self.cache_dir)
        model = cache_path_of(wsha, *size, self.cache_dir) if size is not None else None
        if size is not None and model is not None and model.is_file():
            self.train_size: tuple[int, int] = size
            self._session = make_session(model, threads)
        else:  # a cold cache (or native sizes): torch exports, then the sidecar says the size
            slow = self._torch_side()
            self.train_size = slow.train_size
            if not native:
                write_meta(wsha, self.cache_dir, slow.train_size)
                self._session = slow.model.session(*slow.train_size)

    @property
    def torch_loaded(self) -> bool:
        """Whether this estimator has needed torch (a cold cache, or ``native=True``)."""
        return self._slow is not None

    def _torch_side(self) -> Any:
        if self._slow is None:
            import torch

            from avoidance.depthnet.onnx_backend import OnnxDepthEstimator

            torch.set_num_threads(self.threads)  # the resizes' threads, fixed (determinism)
            self._slow = OnnxDepthEstimator(weights_path=self.weights_path, native=self.native,
                                            threads=self.threads, cache_dir=self.cache_dir)
        return self._slow

    def estimate_batch(self, images: Sequence[NDArray[np.uint8]]) -> list[NDArray[np.float32]]:
        """RGB H x W x 3 uint8 images (same size, one of 160x120/320x240/640x480) -> depth (m)."""
        if len(images) == 0:
            return []
        w, h = check_batch(images)
        if self.native:
            return list(self._torch_side().estimate_batch(images))
        with self._lock:
            x = to_network_input(images, self.train_size, scratch=self._scratch)
            out = self._session.run([OUTPUT_NAME], {INPUT_NAME: x})[0]
            d = np.asarray(out, dtype=np.float32)[:, 0]
            if (w, h) != self.train_size:
                d = upsample_bilinear(d, h, w, scratch=self._scratch)
        return [np.ascontiguousarray(o, dtype=np.float32) for o in d]
