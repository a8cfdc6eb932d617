"""What the depth network accepts as input, and where the shipped weights lie (torch-free)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from avoidance.depthnet.errors import InputImageError

DEFAULT_WEIGHTS_NAME = "depthnet_small.pt"

SUPPORTED_SIZES: frozenset[tuple[int, int]] = frozenset({(160, 120), (320, 240), (640, 480)})
"""(width, height) of the rig's three resolution presets."""


def default_weights_path() -> Path:
    """The shipped weights: ``fixtures/depthnet/depthnet_small.pt`` at the repository root."""
    return Path(__file__).resolve().parents[2] / "fixtures" / "depthnet" / DEFAULT_WEIGHTS_NAME


def check_batch(images: Sequence[NDArray[np.uint8]]) -> tuple[int, int]:
    """(width, height) of a non-empty batch of RGB H x W x 3 uint8 images of one supported
    size; an :class:`InputImageError` naming the image and what is wrong otherwise."""
    shape = images[0].shape
    for i, im in enumerate(images):
        if im.dtype != np.uint8 or im.ndim != 3 or im.shape[2] != 3:
            raise InputImageError(
                f"image {i}: expected H x W x 3 uint8 RGB, got {im.shape} {im.dtype}"
            )
        if im.shape != shape:
            raise InputImageError(
                f"image {i}: all images of a batch must share a size, got {im.shape} vs {shape}"
            )
    h, w = int(shape[0]), int(shape[1])
    if (w, h) not in SUPPORTED_SIZES:
        raise InputImageError(
            f"unsupported resolution {w}x{h}; expected one of "
            f"{sorted(SUPPORTED_SIZES)} (width x height)"
        )
    return w, h


class BatchDepthEstimator:
    """The stack's MonoDepthEstimator shape over ``estimate_batch`` (both rig images in one
    batch): camera id -> depth; a subclass gives ``estimate_batch``."""

    def estimate_batch(self, images: Sequence[NDArray[np.uint8]]) -> list[NDArray[np.float32]]:
        raise NotImplementedError

    def estimate(
        self,
        rgb: Mapping[int, NDArray[np.uint8]],
        depth: Mapping[int, NDArray[np.float32]] | None = None,
    ) -> dict[int, NDArray[np.float32]]:
        """Camera id -> depth (m) of each image; ``depth`` is ignored."""
        ids = sorted(rgb)
        return dict(zip(ids, self.estimate_batch([rgb[i] for i in ids]), strict=True))
