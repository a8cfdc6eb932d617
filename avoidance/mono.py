"""Mono-depth interface (docs/interfaces.md, "Mono depth interface") and the depth oracle.

``oracle`` distorts the ground-truth depth images the harness sends beside the rgb:
``d_hat = (d - offset) / scale * (1 + noise)``, so the refinement must find ``s = scale`` and
``t = offset`` (d = s·d_hat + t). ``cnn`` is the network in ``avoidance/depthnet/``,
imported lazily so the stack runs without torch when it is not asked for.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from avoidance.config import MonoConfig, OracleConfig
from avoidance.errors import MonoDepthError

F32 = NDArray[np.float32]

MIN_MONO_DEPTH = 1e-3


@runtime_checkable
class MonoDepthEstimator(Protocol):
    name: str

    def estimate(
        self, rgb: Mapping[int, np.ndarray], depth: Mapping[int, np.ndarray] | None
    ) -> dict[int, np.ndarray]: ...


class OracleDepthEstimator:
    """Ground truth distorted by an unknown affine map plus seeded noise (and optional junk)."""

    name = "oracle"

    def __init__(self, cfg: OracleConfig, seed: int = 0) -> None:
        self.cfg = cfg
        self._rng = np.random.default_rng(seed)

    def estimate(
        self, rgb: Mapping[int, np.ndarray], depth: Mapping[int, np.ndarray] | None
    ) -> dict[int, np.ndarray]:
        out: dict[int, np.ndarray] = {}
        for cam_id in sorted(rgb):
            if depth is None or cam_id not in depth:
                raise MonoDepthError(
                    f"mono=oracle needs the ground-truth depth of camera {cam_id} beside its rgb "
                    "(the harness sends it when the scenario enables the oracle)"
                )
            d = np.asarray(depth[cam_id], dtype=np.float32)
            noise = self._rng.standard_normal(d.shape).astype(np.float32) * np.float32(self.cfg.noise_rel)
            dh = (d - np.float32(self.cfg.offset_m)) / np.float32(self.cfg.scale) * (1.0 + noise)
            if self.cfg.outlier_fraction > 0.0:
                junk = self._rng.random(d.shape) < self.cfg.outlier_fraction
                dh[junk] = self._rng.uniform(0.05, 20.0, int(junk.sum())).astype(np.float32)
            dh = np.where(np.isfinite(dh), np.maximum(dh, MIN_MONO_DEPTH), np.nan)
            out[cam_id] = dh.astype(np.float32)
        return out


class _BatchEstimator(Protocol):
    def estimate_batch(self, images: Sequence[np.ndarray]) -> list[np.ndarray]: ...


def _torch_estimator(weights_path: Path | None, threads: int) -> _BatchEstimator:
    try:
        import torch

        # the same number of threads everywhere: a different count changes the order of
        # floating-point reductions, and so the depth and the flight (a Dask worker sets
        # OMP_NUM_THREADS=1, a local worker does not)
        torch.set_num_threads(threads)
    except ImportError:
        pass
    try:
        from avoidance.depthnet.estimator import CnnDepthEstimator
    except ImportError as exc:  # also covers a missing torch
        raise MonoDepthError(
            f"mono=cnn: cannot import avoidance.depthnet.estimator.CnnDepthEstimator ({exc}); "
            "install the depth network or run with --mono oracle"
        ) from exc
    return CnnDepthEstimator(weights_path=weights_path)


class CnnMonoDepth:
    """Adapter from ``avoidance.depthnet.estimator.CnnDepthEstimator`` to the interface;
    ``backend`` ``"onnx"`` runs the network with ONNX Runtime (avoidance/depthnet/ort_runtime.py,
    torch-free once the export is cached; avoidance/depthnet/onnx_backend.py exports)."""

    name = "cnn"

    def __init__(
        self,
        weights_path: Path | None = None,
        threads: int = 2,
        backend: str = "torch",
        onnx_cache_dir: Path | None = None,
    ) -> None:
        if backend not in ("torch", "onnx"):
            raise MonoDepthError(f"mono.backend: unknown backend '{backend}' (expected torch or onnx)")
        self.backend = backend
        try:
            if backend == "onnx":
                # torch-free on a warm cache (avoidance/depthnet/ort_runtime.py): torch is most
                # of a stack's start-up, and ONNX Runtime has its own fixed thread count
                from avoidance.depthnet.ort_runtime import OnnxBackendError, OrtDepthEstimator

                try:
                    self._net: _BatchEstimator = OrtDepthEstimator(
                        weights_path=weights_path, threads=threads, cache_dir=onnx_cache_dir
                    )
                except OnnxBackendError as exc:  # no runtime, or no export: not the weights' fault
                    raise MonoDepthError(f"mono=cnn: {exc}") from exc
            else:
                self._net = _torch_estimator(weights_path, threads)
        except MonoDepthError:
            raise
        except Exception as exc:  # wrap whatever the network raises while loading
            raise MonoDepthError(f"mono=cnn ({backend}): cannot load weights {weights_path}: {exc}") from exc

    def estimate(
        self, rgb: Mapping[int, np.ndarray], depth: Mapping[int, np.ndarray] | None
    ) -> dict[int, np.ndarray]:
        ids = sorted(rgb)
        outs = self._net.estimate_batch([np.asarray(rgb[i]) for i in ids])
        return {i: np.asarray(o, dtype=np.float32) for i, o in zip(ids, outs, strict=True)}


def make_estimator(cfg: MonoConfig, seed: int = 0) -> MonoDepthEstimator:
    if cfg.estimator == "oracle":
        return OracleDepthEstimator(cfg.oracle, seed=seed)
    if cfg.estimator == "cnn":
        return CnnMonoDepth(cfg.weights, threads=cfg.cnn_threads, backend=cfg.backend, onnx_cache_dir=cfg.onnx_cache_dir)
    raise MonoDepthError(f"mono.estimator: unknown estimator '{cfg.estimator}' (expected oracle or cnn)")
