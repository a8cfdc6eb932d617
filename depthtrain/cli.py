"""Command lines of depthtrain: ``python -m depthtrain.cli train|eval`` (ci/train_depth, ci/eval_depth)."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from depthtrain.data import DepthSet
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
    _log(f"train {len(data)} images, val {len(val)}")
    for decoder in args.decoders:
        name = f"depthnet_{args.preset}" + ("" if decoder == "lwa" else f"_{decoder}")
        cfg = TrainConfig(preset=args.preset, decoder=decoder, max_steps=args.steps,
                          time_budget_s=args.minutes * 60, seed=args.seed, threads=args.threads,
                          batch_size=args.batch, lr=args.lr,
                          init_from=str(run / f"{name}.pt") if args.resume else None,
                          warmup=0.0 if args.resume else 0.05,
                          name=name + ("_ft" if args.resume else ""))
        _log(f"training {name}: {cfg.model_dump()}")
        _, rec = train(cfg, data, run, val=val, log=_log)
        _log(f"done {name}: {rec['steps']} steps in {float(rec['wall_s']):.0f}s")  # type: ignore[arg-type]
    return 0


def cmd_eval(args: argparse.Namespace) -> int:
    from depthtrain.evaluate import run_evaluation

    report = run_evaluation(Path(args.run_dir), Path(args.weights) if args.weights else None,
                            Path(args.doc) if args.doc else None, log=_log, threads=args.threads,
                            conv_weights=Path(args.conv_weights) if args.conv_weights else None)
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
                   help="continue from RUN_DIR/<name>.pt (new cosine schedule, no warm-up); "
                        "writes <name>_ft.pt")
    t.set_defaults(func=cmd_train)
    e = sub.add_parser("eval", help="Table II on the test sets -> docs/depth.md")
    e.add_argument("--run-dir", default=str(DEFAULT_RUN_DIR))
    e.add_argument("--weights", default=None, help="default: the shipped weights")
    e.add_argument("--doc", default=str(REPO / "docs" / "depth.md"))
    e.add_argument("--threads", type=int, default=2)
    e.add_argument("--conv-weights", default=None,
                   help="3x3-conv-decoder checkpoint (default RUN_DIR/depthnet_small_conv.pt)")
    e.set_defaults(func=cmd_eval)
    args = ap.parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
