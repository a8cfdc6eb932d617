"""Data set files: round trip and errors that name the problem."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from depthtrain.data import DepthSet, TorchDepthSet
from depthtrain.errors import DatasetError


def _set(n: int = 4) -> DepthSet:
    rng = np.random.default_rng(0)
    return DepthSet(rng.integers(0, 256, (n, 8, 10, 3), dtype=np.uint8),
                    rng.uniform(1, 10, (n, 8, 10)).astype(np.float32),
                    np.array([0, 1] * (n // 2), np.int8), np.repeat(np.arange(n // 2), 2).astype(np.int32),
                    np.zeros(n, np.int64), "t")


def test_round_trip(tmp_path: Path) -> None:
    a = _set()
    a.save(tmp_path / "x.npz")
    b = DepthSet.load(tmp_path / "x.npz")
    assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.depth, b.depth) and b.style == "t"


def test_missing_file_named(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="nope.npz"):
        DepthSet.load(tmp_path / "nope.npz")


def test_inconsistent_shapes_rejected() -> None:
    a = _set()
    with pytest.raises(DatasetError, match="depth shape"):
        DepthSet(a.rgb, a.depth[:, :4], a.camera, a.pair, a.world_seed, "t")


def test_augmentation_is_seeded_and_flips_both() -> None:
    ds = TorchDepthSet(_set(), augment=True, seed=3)
    r1, d1 = ds[1]
    r2, d2 = ds[1]
    assert r1.equal(r2) and d1.equal(d2)
    assert r1.shape == (3, 8, 10) and float(r1.min()) >= 0 and float(r1.max()) <= 1
    raw = TorchDepthSet(_set(), augment=False)[1][1]
    assert d1.equal(raw) or d1.equal(raw.flip(-1))


def test_concat_keeps_a_pair_index_per_capture() -> None:
    from depthtrain.data import concat

    a, b = _set(4), _set(6)
    c = concat([a, b], "ab")
    assert len(c) == 10 and c.pair.tolist() == [0, 0, 1, 1, 2, 2, 3, 3, 4, 4]
    assert np.array_equal(c.rgb[4:], b.rgb)


def test_photometric_augmentation_is_seeded_and_keeps_depth() -> None:
    ds = _set(2)
    on = TorchDepthSet(ds, augment=True, seed=3)
    off = TorchDepthSet(ds, augment=True, seed=3, photometric=False)
    (r1, d1), (r2, _d2), (r3, d3) = on[0], on[0], off[0]
    assert torch.equal(r1, r2) and not torch.equal(r1, r3)
    assert torch.equal(d1, d3) and float(r1.min()) >= 0.0 and float(r1.max()) <= 1.0
