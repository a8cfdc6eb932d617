"""Onboard inference: both rig images in one batch through the depth network.

``CnnDepthEstimator`` is what the stack's ``cnn`` mono-depth source (avoidance/mono.py) wraps.

Resolution: by default every image is resized to the resolution the network was trained at (the
checkpoint's ``train_width`` x ``train_height``, 160x120 for the shipped weights), run, and the
depth is resized back (bilinear) to the input size. The network is fully convolutional, but it
learnt the apparent size of obstacles at the training resolution; running at that resolution is
both the fastest and (measured in docs/depth.md) the more accurate choice. ``native=True`` runs
the network at the input resolution instead.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from numpy.typing import NDArray

from avoidance.depthnet.checkpoint import load_checkpoint
from avoidance.depthnet.inputs import (
    SUPPORTED_SIZES,
    BatchDepthEstimator,
    check_batch,
    default_weights_path,
)

__all__ = ["SUPPORTED_SIZES", "CnnDepthEstimator"]


class CnnDepthEstimator(BatchDepthEstimator):
    """Monocular depth from RGB with the paper's network (float32 metres out, up to scale)."""

    name = "cnn"

    def __init__(
        self,
        weights_path: str | Path | None = None,
        device: str = "cpu",
        native: bool = False,
    ) -> None:
        path = Path(weights_path) if weights_path is not None else default_weights_path()
        self.weights_path = path
        self.device = torch.device(device)
        self.model, self.meta = load_checkpoint(path, device=str(self.device))
        self.native = native
        self.train_size: tuple[int, int] = (
            int(self.meta.get("train_width", 160)),
            int(self.meta.get("train_height", 120)),
        )
        if self.device.type == "cpu":
            self.model = self.model.to(memory_format=torch.channels_last)  # type: ignore[call-overload]

    def estimate_batch(self, images: Sequence[NDArray[np.uint8]]) -> list[NDArray[np.float32]]:
        """RGB H x W x 3 uint8 images (same size, one of 160x120/320x240/640x480) -> depth (m)."""
        if len(images) == 0:
            return []
        w, h = check_batch(images)
        x = torch.from_numpy(np.stack(images)).to(self.device)
        x = x.permute(0, 3, 1, 2).float().div_(255.0)
        run_w, run_h = (w, h) if self.native else self.train_size
        with torch.inference_mode():
            if (run_w, run_h) != (w, h):
                x = F.interpolate(x, size=(run_h, run_w), mode="bilinear", align_corners=False,
                                  antialias=True)
            if self.device.type == "cpu":
                x = x.contiguous(memory_format=torch.channels_last)
            d = self.model(x)
            if (run_w, run_h) != (w, h):
                d = F.interpolate(d, size=(h, w), mode="bilinear", align_corners=False)
        out = d[:, 0].float().cpu().numpy()
        return [np.ascontiguousarray(o, dtype=np.float32) for o in out]
