"""Depth data sets on disk and as torch datasets.

A data set is one ``.npz`` (uncompressed) with arrays

* ``rgb``    N x H x W x 3 uint8
* ``depth``  N x H x W float32, z-depth in metres; 0 where invalid (sky / beyond far plane)
* ``camera`` N int8 (0 left, 1 right), ``pair`` N int32 (index of the capture both share),
* ``world_seed`` N int64, and the scalar string ``style`` (the world style name).

Generated data lives under ``runs/`` (gitignored); only a tiny test set is committed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from numpy.typing import NDArray
from torch.utils.data import Dataset

from depthtrain.errors import DatasetError


@dataclass
class DepthSet:
    """In-memory (RGB, depth) pairs of one data set."""

    rgb: NDArray[np.uint8]
    depth: NDArray[np.float32]
    camera: NDArray[np.int8]
    pair: NDArray[np.int32]
    world_seed: NDArray[np.int64]
    style: str

    def __post_init__(self) -> None:
        n = self.rgb.shape[0]
        if self.rgb.ndim != 4 or self.rgb.shape[3] != 3 or self.rgb.dtype != np.uint8:
            raise DatasetError(f"rgb must be N x H x W x 3 uint8, got {self.rgb.shape} {self.rgb.dtype}")
        if self.depth.shape != self.rgb.shape[:3]:
            raise DatasetError(f"depth shape {self.depth.shape} != rgb shape {self.rgb.shape[:3]}")
        for name in ("camera", "pair", "world_seed"):
            if getattr(self, name).shape != (n,):
                raise DatasetError(f"{name} must have shape ({n},), got {getattr(self, name).shape}")

    def __len__(self) -> int:
        return int(self.rgb.shape[0])

    def subset(self, idx: NDArray[np.integer]) -> DepthSet:
        return DepthSet(self.rgb[idx], self.depth[idx], self.camera[idx], self.pair[idx],
                        self.world_seed[idx], self.style)

    def save(self, path: str | Path) -> None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez_compressed(tmp, rgb=self.rgb, depth=self.depth, camera=self.camera,
                            pair=self.pair, world_seed=self.world_seed, style=np.array(self.style))
        tmp.replace(path)

    @staticmethod
    def load(path: str | Path) -> DepthSet:
        path = Path(path)
        if not path.is_file():
            raise DatasetError(f"data set not found: {path}")
        try:
            with np.load(path, allow_pickle=False) as z:
                return DepthSet(z["rgb"], z["depth"].astype(np.float32), z["camera"].astype(np.int8),
                                z["pair"].astype(np.int32), z["world_seed"].astype(np.int64),
                                str(z["style"]))
        except KeyError as exc:
            raise DatasetError(f"{path}: missing array {exc}") from exc
        except (OSError, ValueError) as exc:
            raise DatasetError(f"cannot read data set {path}: {exc}") from exc


class DepthSetBuilder:
    """Collects captures (both cameras of one pose share a ``pair`` index) into a DepthSet."""

    def __init__(self) -> None:
        self._rgb: list[NDArray[np.uint8]] = []
        self._depth: list[NDArray[np.float32]] = []
        self._camera: list[int] = []
        self._pair: list[int] = []
        self._world_seed: list[int] = []
        self._next_pair = 0

    def add_capture(self, images: Sequence[tuple[int, NDArray[np.uint8], NDArray[np.float32]]],
                    world_seed: int) -> None:
        """One pose: ``(camera_id, rgb, depth)`` of each camera, in camera order."""
        for cam, rgb, depth in images:
            self._rgb.append(rgb)
            self._depth.append(depth)
            self._camera.append(cam)
            self._pair.append(self._next_pair)
            self._world_seed.append(int(world_seed))
        self._next_pair += 1

    def build(self, style: str) -> DepthSet:
        return DepthSet(np.stack(self._rgb), np.stack(self._depth), np.array(self._camera, dtype=np.int8),
                        np.array(self._pair, dtype=np.int32), np.array(self._world_seed, dtype=np.int64),
                        style)


def concat(sets: list[DepthSet], style: str) -> DepthSet:
    """Concatenate data sets of the same resolution; pair indices of each later set are shifted
    past the earlier ones', so a pair index still names one capture."""
    if not sets:
        raise DatasetError("concat needs at least one data set")
    pairs, base = [], 0
    for s in sets:
        pairs.append(s.pair + base)
        base += int(s.pair.max()) + 1 if len(s) else 0
    return DepthSet(
        np.concatenate([s.rgb for s in sets]), np.concatenate([s.depth for s in sets]),
        np.concatenate([s.camera for s in sets]), np.concatenate(pairs).astype(np.int32),
        np.concatenate([s.world_seed for s in sets]), style)


class TorchDepthSet(Dataset[tuple[torch.Tensor, torch.Tensor]]):
    """(rgb 3 x H x W float in [0, 1], depth 1 x H x W) with seeded augmentation.

    Augmentation (training only): horizontal flip (a flipped left image looks like a right
    one, which the rig has too), and brightness / contrast / saturation jitter; with
    ``photometric`` also a colour cast (per-channel gains), gamma and sensor noise, so the
    network leans less on the few palettes and lights it was shown. The generator is per item:
    seed, epoch and index fix it, so a run is reproducible with any worker count.
    """

    def __init__(self, data: DepthSet, augment: bool, seed: int = 0, photometric: bool = True) -> None:
        self.data = data
        self.augment = augment
        self.photometric = photometric
        self.seed = seed
        self.epoch = 0

    def __len__(self) -> int:
        return len(self.data)

    def __getitem__(self, i: int) -> tuple[torch.Tensor, torch.Tensor]:
        rgb = torch.from_numpy(self.data.rgb[i]).permute(2, 0, 1).float() / 255.0
        depth = torch.from_numpy(self.data.depth[i]).unsqueeze(0)
        if self.augment:
            rng = np.random.default_rng([self.seed, self.epoch, i])
            if rng.random() < 0.5:
                rgb, depth = rgb.flip(-1), depth.flip(-1)
            b, c, s = rng.uniform(0.75, 1.25), rng.uniform(0.75, 1.25), rng.uniform(0.7, 1.3)
            gray = rgb.mean(dim=0, keepdim=True)
            rgb = gray + (rgb - gray) * s
            rgb = (rgb - rgb.mean()) * c + rgb.mean()
            rgb = (rgb * b).clamp(0.0, 1.0)
            if self.photometric:
                gains = torch.from_numpy(rng.uniform(0.88, 1.12, (3, 1, 1)).astype(np.float32))
                gamma = float(rng.uniform(0.75, 1.35))
                sigma = float(rng.uniform(0.0, 0.025))
                noise = torch.from_numpy(rng.standard_normal(rgb.shape).astype(np.float32))
                rgb = ((rgb * gains).clamp(0.0, 1.0) ** gamma + sigma * noise).clamp(0.0, 1.0)
        return rgb.contiguous(), depth.contiguous()
