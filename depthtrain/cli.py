"""Command lines of depthtrain: ``python -m depthtrain.cli train|eval`` (ci/train_depth, ci/eval_depth)."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from depthtrain.data import DepthSet, concat
from depthtrain.errors import DatasetError
from depthtrain.generate import GenConfig, generate_all
from depthtrain.train import TrainConfig, train

REPO = Path(__file__).resolve().parents[1]
DEFAULT_RUN_DIR = REPO / "runs" / "depth"


def _log(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", flush=True)


def cmd_train(args: argparse.Namespace) -> int:
    run = Path(args.run_dir)
    gen = GenConfig(seed=args.seed)
    paths = generate_all(gen, run / "data", log=_log)
    data = DepthSet.load(paths["train"])
    val = DepthSet.load(paths["val"])
    suffix = ""
    if args.varied_worlds > 0:
        vpath = generate_all(gen.model_copy(update={"varied_worlds": args.varied_worlds}), run / "data",
                             log=_log, only=("train_varied",))["train_varied"]
        data = concat([data, DepthSet.load(vpath)], f"{data.style}+varied")
    if args.data == "harness":
        data, val = harness_training_data(run, data, args.harness_worlds, args.harness_poses,
                                          args.procedural_fraction, args.seed,
                                          varied=args.harness_varied,
                                          flight_worlds=args.harness_flight_worlds,
                                          people_worlds=args.harness_people,
                                          close_worlds=args.harness_close,
                                          trunk_worlds=args.harness_trunks)
        suffix = "_harness"
    _log(f"train {len(data)} images ({data.style}), val {len(val)} ({val.style})")
    init_from = Path(args.init_from) if args.init_from else None
    for decoder in args.decoders:
        name = f"depthnet_{args.preset}" + ("" if decoder == "lwa" else f"_{decoder}")
        cont = init_from is not None
        cfg = TrainConfig(preset=args.preset, decoder=decoder, max_steps=args.steps,
                          time_budget_s=args.minutes * 60, seed=args.seed, threads=args.threads,
                          batch_size=args.batch, lr=args.lr,
                          init_from=str(init_from) if cont else None,
                          warmup=0.0 if cont else 0.05, resume=args.resume,
                          val_every=args.val_every, checkpoint_every=args.checkpoint_every,
                          name=args.name or name + suffix + ("_ft" if cont else ""))
        _log(f"training {cfg.name}: {cfg.model_dump()}")
        _, rec = train(cfg, data, run, val=val, log=_log)
        _log(f"done {cfg.name}: {rec['steps']} steps in {float(rec['wall_s']):.0f}s, best val delta1 "  # type: ignore[arg-type]
             f"{rec['best_val_delta1']} at step {rec['best_step']}")
    return 0


def harness_training_data(
    run: Path, procedural: DepthSet, n_worlds: int, poses: int, procedural_fraction: float,
    seed: int, varied: bool = False, flight_worlds: int = 0, people_worlds: int = 0,
    close_worlds: int = 0, trunk_worlds: int = 0,
) -> tuple[DepthSet, DepthSet]:
    """Fine-tuning data: vehicle/ worlds (HARNESS_TRAIN_WORLDS, or with ``varied``
    HARNESS_VARIED_WORLDS; train seeds) through the vehicle's rig at 160x120, plus a seeded
    ``procedural_fraction`` of the procedural training pairs (so the network keeps what it learnt
    there); validation on separate harness world seeds (always HARNESS_TRAIN_WORLDS, so runs
    with and without ``varied`` are validated on the same images). ``flight_worlds`` more worlds
    (seeds from HARNESS_FLIGHT_SEED0) are seen through the paper's ``flight`` rig (110 deg x 2),
    so the network learns the wide rig's perspective too. ``people_worlds`` more worlds (seeds
    from HARNESS_PEOPLE_SEED0) of the training-only people variants (HARNESS_PEOPLE_WORLDS).
    ``close_worlds`` more worlds (seeds from HARNESS_CLOSE_SEED0) of HARNESS_CLOSE_WORLDS, seen
    from 0.6-3 m of their beams, slabs, boxes and walls (harness_data.close_poses).
    ``trunk_worlds`` more worlds (seeds from HARNESS_TRUNK_SEED0) of HARNESS_TRUNK_WORLDS, seen
    from 0.3-1.5 m of their trunks (harness_data.trunk_poses)."""
    from depthtrain.harness_data import (
        HARNESS_CLOSE_SEED0,
        HARNESS_CLOSE_WORLDS,
        HARNESS_FLIGHT_SEED0,
        HARNESS_PEOPLE_SEED0,
        HARNESS_PEOPLE_WORLDS,
        HARNESS_TRAIN_SEED0,
        HARNESS_TRAIN_WORLDS,
        HARNESS_TRUNK_SEED0,
        HARNESS_TRUNK_WORLDS,
        HARNESS_VAL_SEED0,
        HARNESS_VARIED_WORLDS,
        cached_harness_set,
        harness_train_seeds,
    )

    d = run / "data"
    worlds, tag = (HARNESS_VARIED_WORLDS, "varied_") if varied else (HARNESS_TRAIN_WORLDS, "")
    # (option, count, first seed, what, file tag, presets, rig) of the extra splits, in seed order;
    # every clash is refused before anything is rendered
    splits = [("--harness-worlds", n_worlds, HARNESS_TRAIN_SEED0, "", "", worlds, "sim", "line"),
              ("--harness-flight-worlds", flight_worlds, HARNESS_FLIGHT_SEED0, "flight-rig", f"{tag}flight",
               worlds, "flight", "line"),
              ("--harness-people", people_worlds, HARNESS_PEOPLE_SEED0, "people", "people",
               HARNESS_PEOPLE_WORLDS, "sim", "line"),
              ("--harness-close", close_worlds, HARNESS_CLOSE_SEED0, "close-up", "close",
               HARNESS_CLOSE_WORLDS, "sim", "close"),
              ("--harness-trunks", trunk_worlds, HARNESS_TRUNK_SEED0, "trunk close-up", "trunk",
               HARNESS_TRUNK_WORLDS, "sim", "trunk")]
    for i, (flag, n_a, seed0_a, *_) in enumerate(splits):
        for _, n_b, seed0_b, what, *_ in splits[i + 1:]:
            if n_a > 0 and n_b > 0 and seed0_a + n_a > seed0_b:
                raise DatasetError(f"{flag} {n_a} runs into the {what} world seeds ({seed0_b}+)")
    tr = cached_harness_set(d / f"train_harness_{tag}{n_worlds}x{poses}_160x120.npz", worlds,
                            harness_train_seeds(n_worlds, HARNESS_TRAIN_SEED0), poses, "160x120",
                            log=_log, seed=seed)
    va = cached_harness_set(d / "val_harness_160x120.npz", HARNESS_TRAIN_WORLDS,
                            harness_train_seeds(12, HARNESS_VAL_SEED0), 4, "160x120", log=_log,
                            seed=seed)
    parts = [DepthSet.load(tr)]
    for _, n, seed0, _, name, sets, rig, sampler in splits[1:]:
        if n > 0:
            parts.append(DepthSet.load(cached_harness_set(
                d / f"train_harness_{name}_{n}x{poses}_160x120.npz", sets, harness_train_seeds(n, seed0),
                poses, "160x120", log=_log, seed=seed, rig_preset=rig, poses=sampler)))
    if procedural_fraction > 0:
        pairs = np.unique(procedural.pair)
        rng = np.random.default_rng([seed, 5])
        keep = rng.choice(pairs, size=int(round(procedural_fraction * len(pairs))), replace=False)
        parts.append(procedural.subset(np.nonzero(np.isin(procedural.pair, keep))[0]))
    return concat(parts, "harness+procedural" if len(parts) > 1 else "harness"), DepthSet.load(va)


def cmd_eval(args: argparse.Namespace) -> int:
    from depthtrain.evaluate import run_evaluation

    report = run_evaluation(Path(args.run_dir), Path(args.weights) if args.weights else None,
                            Path(args.doc) if args.doc else None, log=_log, threads=args.threads,
                            conv_weights=Path(args.conv_weights) if args.conv_weights else None,
                            config=Path(args.config) if args.config else None,
                            overrides=args.set, proposal=args.propose)
    print(json.dumps(report, indent=1))
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="depthtrain")
    sub = ap.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("train", help="generate data (cached) and train")
    t.add_argument("--run-dir", default=str(DEFAULT_RUN_DIR))
    t.add_argument("--preset", default="small", choices=["small", "base"])
    t.add_argument("--decoders", nargs="+", default=["lwa"], choices=["lwa", "conv"])
    t.add_argument("--steps", type=int, default=3000)
    t.add_argument("--minutes", type=float, default=25.0, help="wall budget per model")
    t.add_argument("--batch", type=int, default=8)
    t.add_argument("--threads", type=int, default=2)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--lr", type=float, default=2e-3)
    t.add_argument("--resume", action="store_true",
                   help="continue the run RUN_DIR/<name>_state.pt where it stopped (same schedule, "
                        "batch order and augmentation; the budgets count all sessions); starts "
                        "afresh when there is no state yet")
    t.add_argument("--name", default=None, help="run name (files RUN_DIR/<name>*.pt); default from "
                                                "preset, decoder, data and --init-from")
    t.add_argument("--init-from", default=None,
                   help="start from this checkpoint (e.g. the shipped weights); writes <name>_ft.pt")
    t.add_argument("--val-every", type=int, default=200,
                   help="validation loss and delta1 every N steps; the best delta1 is kept as <name>_best.pt")
    t.add_argument("--checkpoint-every", type=int, default=200, help="resume state every N steps")
    t.add_argument("--varied-worlds", type=int, default=0,
                   help="add N worlds of the training-only 'varied' procedural style (palettes, "
                        "textures, grounds, light, trunk radii)")
    t.add_argument("--harness-varied", action="store_true",
                   help="harness data from the varied presets too (thin/thick trunks, dense boxes, "
                        "more walls)")
    t.add_argument("--data", default="procedural", choices=["procedural", "harness"],
                   help="procedural: depthtrain's own scenes; harness: vehicle/ worlds rendered by "
                        "the vehicle's rig (train seeds, disjoint from the harness test set) plus "
                        "--procedural-fraction of the procedural pairs")
    t.add_argument("--harness-worlds", type=int, default=240, help="harness training worlds")
    t.add_argument("--harness-poses", type=int, default=5, help="captures per harness world")
    t.add_argument("--harness-flight-worlds", type=int, default=0,
                   help="add N harness worlds seen through the paper's flight rig (110 deg x 2); "
                        "measured: two focal lengths in one set cost the sim rig's metric scale "
                        "(validation delta1 0.835 -> 0.40-0.74; docs/stack.md, seventh session)")
    t.add_argument("--harness-close", type=int, default=0,
                   help="add N training-only close-up harness worlds (obstacles3d, boxes, walls seen "
                        "from 0.6-3 m of their beams, slabs, boxes and walls)")
    t.add_argument("--harness-trunks", type=int, default=0,
                   help="add N training-only trunk close-up harness worlds (dense, thick and thin "
                        "forests seen from 0.3-1.5 m of a trunk, anywhere across the view)")
    t.add_argument("--harness-people", type=int, default=0,
                   help="add N training-only harness worlds with people (capsules in bark and wall "
                        "textures among trees; never the moving preset's cloth)")
    t.add_argument("--procedural-fraction", type=float, default=0.5)
    t.set_defaults(func=cmd_train)
    e = sub.add_parser("eval", help="Table II on the test sets -> docs/depth.md")
    e.add_argument("--run-dir", default=str(DEFAULT_RUN_DIR))
    e.add_argument("--weights", default=None, help="default: the shipped weights")
    e.add_argument("--doc", default=str(REPO / "docs" / "depth.md"))
    e.add_argument("--threads", type=int, default=2)
    e.add_argument("--conv-weights", default=None,
                   help="3x3-conv-decoder checkpoint (default RUN_DIR/depthnet_small_conv.pt)")
    e.add_argument("--config", default=None,
                   help="stack config YAML of the refinement (default: fixtures/avoidance/default.yaml, "
                        "the file the stack flies with)")
    e.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a key of that config (e.g. refine.model=scale), to measure a "
                        "proposed change; the doc names the overrides")
    e.add_argument("--propose", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="another configuration (a proposed change, or the one flown before): its "
                        "refinement gets rows of its own beside the flying config's")
    e.set_defaults(func=cmd_eval)
    args = ap.parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
