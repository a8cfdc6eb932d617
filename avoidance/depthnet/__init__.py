"""Fast monocular depth network of the paper (§III-A): ConvNeXt V2 encoder, LWA decoder, PPM head,
scaling block; the scale-invariant loss; Table II metrics; and the onboard inference wrapper.

Flies on the drone: imports nothing from hil/, vehicle/ or depthtrain/. The names below load on
first use, so that importing a torch-free part of the package (avoidance.depthnet.ort_runtime,
the ONNX Runtime path of a warm cache) does not import torch.
"""

from __future__ import annotations

import importlib
from typing import Any

_WHERE = {
    "DepthMetrics": "avoidance.depthnet.metrics",
    "depth_metrics": "avoidance.depthnet.metrics",
    "DepthNet": "avoidance.depthnet.model",
    "DepthNetConfig": "avoidance.depthnet.model",
    "preset_config": "avoidance.depthnet.model",
    "DepthNetError": "avoidance.depthnet.errors",
    "InputImageError": "avoidance.depthnet.errors",
    "WeightsError": "avoidance.depthnet.errors",
    "silog_loss": "avoidance.depthnet.loss",
}

__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(importlib.import_module(_WHERE[name]), name)
    raise AttributeError(f"module 'avoidance.depthnet' has no attribute {name!r}")
