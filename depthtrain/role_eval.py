"""How far the network reads each kind of object: depth by obstacle role and range.

Table II mixes every pixel of a view, so a network that reads trees right and beams three times
too far can still score well. This check renders worlds of a vehicle/ preset through the
vehicle's rig at poses along the start->goal line (the views of Table II's harness column),
renders each pose again once per obstacle role with that role's obstacles removed, and takes the
pixels whose depth changed as that role's (nearer by more than 5 cm). For each role and range bin
it reports the median of refined / true depth over the pixels, the share within 1.25x, and the
share read more than 1.5x too far ("refined" = the stack's refinement with the flying config, a
fresh state per pair). World seeds 82000+ are used by nothing else (training 60000-68999,
validation 70000+, Table II 50000+ and 80000-80007, the people check 81000+).

    .venv/bin/python -m depthtrain.role_eval --preset obstacles3d --weights fixtures/depthnet/depthnet_small.pt
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

ROLE_CHECK_SEED0 = 82_000
RANGE_BINS_M: tuple[float, ...] = (0.0, 3.0, 8.0)
#: ``--near``: the first bin split where the trunk close-ups matter (contacts come within 1 m)
NEAR_BINS_M: tuple[float, ...] = (0.0, 1.0, 1.5, 3.0, 8.0)


def role_mask(with_role: np.ndarray, without: np.ndarray) -> np.ndarray:
    """The pixels that the removed obstacles occupied: valid depth with them, and without them
    either sky (depth <= 0) or more than 5 cm farther."""
    return (with_role > 0) & ((without <= 0) | (with_role < without - 0.05))


def render_role_set(preset: str, n_worlds: int, poses: int, seed: int = 0,
                    sampler: str = "line") -> list[dict[str, Any]]:
    """Captures of ``preset`` worlds: per pose the two images, their true depth, and per role the
    mask of its pixels in each image (``sampler``: harness_data.POSE_SAMPLERS, "line" along the
    start->goal line, "trunk" close-ups of trunks)."""
    from depthtrain.harness_data import captures_along_line, captures_at, harness_world
    from vehicle.rig import RigConfig
    from vehicle.sim import SimConfig

    cfg = SimConfig(rig=RigConfig(preset="sim", resolution="160x120"))
    out: list[dict[str, Any]] = []
    for ws in range(ROLE_CHECK_SEED0, ROLE_CHECK_SEED0 + n_worlds):
        world: Any = harness_world(preset, ws)
        roles = sorted({o.role for o in world.obstacles})
        chosen, caps = captures_along_line(cfg, world, ws, poses, seed, poses=sampler)
        masks: dict[str, list[list[np.ndarray]]] = {}
        for role in roles:
            bare = dataclasses.replace(world, obstacles=tuple(o for o in world.obstacles if o.role != role))
            masks[role] = [[role_mask(z, zb) for (_, _, z), (_, _, zb) in zip(cap, bare_cap, strict=True)]
                           for cap, bare_cap in zip(caps, captures_at(cfg, bare, ws, chosen), strict=True)]
        for k, cap in enumerate(caps):
            out.append({"world": ws, "rgb": [c[1] for c in cap], "depth": [c[2] for c in cap],
                        "masks": {r: masks[r][k] for r in roles}})
    return out


def evaluate(captures: list[dict[str, Any]], weights: Path | None,
             bins: tuple[float, ...] = RANGE_BINS_M) -> dict[str, Any]:
    """Per role and range bin: pixels, median refined / true depth, share within 1.25x, share
    more than 1.5x too far."""
    from avoidance.depthnet.estimator import CnnDepthEstimator
    from depthtrain.evaluate import HARNESS_SPLIT, flying_config, refiner_rig
    from depthtrain.refinement import StackRefiner

    est = CnnDepthEstimator(weights)
    with tempfile.TemporaryDirectory() as tmp:
        refiner = StackRefiner(refiner_rig(HARNESS_SPLIT, 160, 120, Path(tmp)), flying_config())
    logs: dict[tuple[str, int], list[np.ndarray]] = {}
    for c in captures:
        preds = est.estimate_batch(c["rgb"])
        refined = refiner.refine_pair((c["rgb"][0], c["rgb"][1]), (preds[0], preds[1]))
        for k, z in enumerate(c["depth"]):
            for role, ms in c["masks"].items():
                for b, (lo, hi) in enumerate(zip(bins[:-1], bins[1:], strict=True)):
                    m = ms[k] & (z >= lo) & (z < hi)
                    if m.any():
                        logs.setdefault((role, b), []).append(np.log(refined[k][m] / z[m]))
    rep: dict[str, Any] = {"weights": str(weights) if weights else "shipped", "roles": {}}
    for (role, b), parts in sorted(logs.items()):
        v = np.concatenate(parts)
        rep["roles"].setdefault(role, []).append({
            "range_m": [bins[b], bins[b + 1]], "pixels": int(v.size),
            "median_ratio": round(float(np.exp(np.median(v))), 3),
            "within_1.25": round(float(np.mean(np.abs(v) < np.log(1.25))), 3),
            "far_1.5": round(float(np.mean(v > np.log(1.5))), 3)})
    return rep


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m depthtrain.role_eval", description=__doc__.split("\n")[0])
    ap.add_argument("--preset", default="obstacles3d", help="a vehicle/ world preset or training variant")
    ap.add_argument("--weights", action="append", default=[], help="checkpoint(s); default: the shipped weights")
    ap.add_argument("--worlds", type=int, default=10)
    ap.add_argument("--poses", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--sampler", default="line", choices=["line", "trunk"],
                    help="poses: along the start->goal line, or close-ups of trunks (0.3-1.5 m)")
    ap.add_argument("--near", action="store_true", help=f"range bins {list(NEAR_BINS_M)} m")
    args = ap.parse_args(argv)
    import torch
    torch.set_num_threads(args.threads)
    caps = render_role_set(args.preset, args.worlds, args.poses, sampler=args.sampler)
    for w in args.weights or [None]:
        rep = evaluate(caps, Path(w) if w else None, NEAR_BINS_M if args.near else RANGE_BINS_M)
        rep["preset"], rep["sampler"] = args.preset, args.sampler
        print(json.dumps(rep), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
