"""Ship trained weights: ``python -m depthtrain.ship RUN_CHECKPOINT [--tiny-test-set SPLIT.npz]``.

Copies the checkpoint to fixtures/depthnet/depthnet_small.pt (or ``--out PATH``) as a float16 state dict (a few MB)
and, optionally, writes the tiny committed test set fixtures/depthnet/tiny_test.npz (a few
pairs of a test split, < 1 MB) that the unit tests use.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from avoidance.depthnet.checkpoint import default_weights_path, load_checkpoint, save_checkpoint
from depthtrain.data import DepthSet, concat


def ship_weights(src: Path, dst: Path | None = None) -> Path:
    model, meta = load_checkpoint(src)
    dst = dst or default_weights_path()
    save_checkpoint(dst, model, {**meta, "source": src.name, "dtype": "float16"}, half=True)
    return dst


def tiny_test_set(sources: list[Path], pairs_each: int, dst: Path) -> Path:
    """The first ``pairs_each`` pairs of every source set, in one file."""
    parts = []
    for src in sources:
        ds = DepthSet.load(src)
        keep = np.isin(ds.pair, np.unique(ds.pair)[::max(1, len(np.unique(ds.pair)) // pairs_each)][:pairs_each])
        parts.append(ds.subset(np.nonzero(keep)[0]))
    offset = 0
    for p in parts:  # make pair ids unique across sources
        p.pair = (p.pair - p.pair.min() + offset).astype(np.int32)
        offset = int(p.pair.max()) + 1
    out = concat(parts, "tiny_test")
    out.save(dst)
    return dst


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="depthtrain.ship")
    ap.add_argument("checkpoint", type=Path)
    ap.add_argument("--tiny-test-set", type=Path, nargs="*", default=[])
    ap.add_argument("--pairs-each", type=int, default=3)
    ap.add_argument("--out", type=Path, default=None,
                    help="write the float16 weights here instead of the shipped path (a candidate to "
                         "evaluate before it replaces the weights every flight uses)")
    args = ap.parse_args(argv)
    dst = ship_weights(args.checkpoint, args.out)
    print(f"shipped {args.checkpoint} -> {dst} ({dst.stat().st_size / 1e6:.2f} MB)")
    if args.tiny_test_set:
        t = tiny_test_set(args.tiny_test_set, args.pairs_each, dst.parent / "tiny_test.npz")
        print(f"tiny test set -> {t} ({t.stat().st_size / 1e6:.2f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
