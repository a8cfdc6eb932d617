"""How far the network reads people: depth on person pixels only, by range.

The moving-obstacle scenario's collisions are walkers that only the network ranges (outside the
stereo overlap), and Table II's sets mix people with everything else. This check renders worlds
of the ``moving`` preset (people in its ``cloth``, at t = 0) through the vehicle's rig at poses
along the start->goal line, renders each pose again with the people removed, and takes the pixels
whose depth changed as the people's. For each person blob (a connected component of at least
``min_px`` pixels) it compares the network's median depth over the blob with the truth's: the
ratio predicted / true, binned by true range. World seeds 81000+ are used by nothing else
(training 60000-67999, validation 70000+, Table II 50000+ and 80000-80007).

    .venv/bin/python -m depthtrain.people_eval --weights fixtures/depthnet/depthnet_small.pt
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np

PEOPLE_CHECK_SEED0 = 81_000
RANGE_BINS_M: tuple[float, ...] = (1.0, 3.0, 5.0, 7.0, 10.0)


def person_blobs(with_people: np.ndarray, without: np.ndarray, min_px: int = 12) -> list[np.ndarray]:
    """Boolean masks of the connected regions where the people changed the depth (nearer by
    more than 5 cm), each at least ``min_px`` pixels."""
    changed = ((with_people > 0) & ((without <= 0) | (with_people < without - 0.05))).astype(np.uint8)
    n, lab = cv2.connectedComponents(changed, connectivity=8)
    out = [lab == k for k in range(1, n)]
    return [m for m in out if int(m.sum()) >= min_px]


def render_check_set(n_worlds: int, poses: int, seed: int = 0) -> list[dict[str, Any]]:
    """Captures of moving-preset worlds: rgb, true depth, and the person blobs of each image."""
    from depthtrain.harness_data import captures_along_line, captures_at
    from vehicle.rig import RigConfig
    from vehicle.sim import SimConfig
    from vehicle.worlds import generate_world

    cfg = SimConfig(rig=RigConfig(preset="sim", resolution="160x120"))
    out: list[dict[str, Any]] = []
    for ws in range(PEOPLE_CHECK_SEED0, PEOPLE_CHECK_SEED0 + n_worlds):
        world = generate_world("moving", ws)
        bare = dataclasses.replace(world, obstacles=tuple(o for o in world.obstacles if o.role != "person"))
        chosen, caps = captures_along_line(cfg, world, ws, poses, seed)
        for cap, bare_cap in zip(caps, captures_at(cfg, bare, ws, chosen), strict=True):
            pair = []
            for (cam, rgb, z), (_, _, zb) in zip(cap, bare_cap, strict=True):
                pair.append({"world": ws, "camera": cam, "rgb": rgb, "depth": z,
                             "blobs": person_blobs(z, zb)})
            out.append({"pair": pair})
    return out


def evaluate(captures: list[dict[str, Any]], weights: Path | None, refine: bool = True) -> dict[str, Any]:
    """Per-range statistics of predicted / true depth over the person blobs (mono, and refined
    by the stack's refinement with the flying config, a fresh state per pair)."""
    from avoidance.depthnet.estimator import CnnDepthEstimator
    from depthtrain.evaluate import HARNESS_SPLIT, flying_config, refiner_rig
    from depthtrain.refinement import StackRefiner

    est = CnnDepthEstimator(weights)
    refiner = None
    if refine:
        import tempfile
        with tempfile.TemporaryDirectory() as tmp:
            refiner = StackRefiner(refiner_rig(HARNESS_SPLIT, 160, 120, Path(tmp)), flying_config())
    rows: dict[str, list[tuple[float, float]]] = {"mono": [], "refined": []}
    for c in captures:
        imgs = [x["rgb"] for x in c["pair"]]
        preds = est.estimate_batch(imgs)
        refined = refiner.refine_pair((imgs[0], imgs[1]), (preds[0], preds[1])) if refiner else None
        for k, x in enumerate(c["pair"]):
            for m in x["blobs"]:
                true = float(np.median(x["depth"][m]))
                rows["mono"].append((true, float(np.median(preds[k][m])) / true))
                if refined is not None:
                    rows["refined"].append((true, float(np.median(refined[k][m])) / true))
    rep: dict[str, Any] = {"weights": str(weights) if weights else "shipped", "blobs": len(rows["mono"])}
    for kind, vals in rows.items():
        if not vals:
            continue
        arr = np.asarray(vals)
        bins = []
        for lo, hi in zip(RANGE_BINS_M[:-1], RANGE_BINS_M[1:], strict=True):
            sel = arr[(arr[:, 0] >= lo) & (arr[:, 0] < hi), 1]
            if len(sel):
                bins.append({"range_m": [lo, hi], "n": int(len(sel)),
                             "median_ratio": round(float(np.median(sel)), 3),
                             "mean_abs_log_ratio": round(float(np.mean(np.abs(np.log(sel)))), 3),
                             "within_1.25": round(float(np.mean(np.abs(np.log(sel)) < np.log(1.25))), 3)})
        rep[kind] = bins
    return rep


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m depthtrain.people_eval", description=__doc__.split("\n")[0])
    ap.add_argument("--weights", action="append", default=[], help="checkpoint(s); default: the shipped weights")
    ap.add_argument("--worlds", type=int, default=16)
    ap.add_argument("--poses", type=int, default=6)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)
    import torch
    torch.set_num_threads(args.threads)
    caps = render_check_set(args.worlds, args.poses)
    for w in args.weights or [None]:
        print(json.dumps(evaluate(caps, Path(w) if w else None)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
