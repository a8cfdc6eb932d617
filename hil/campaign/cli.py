"""``hil campaign`` and ``hil faults`` (registered by hil.cli)."""

from __future__ import annotations

import argparse
import shlex
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from hil.campaign.campaign import END_AFTER_GOAL_S

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_HARNESS = 0, 1, 2, 3


@contextmanager
def progress_bar(total: int, label: str, quiet: bool) -> Iterator[Callable[[dict[str, Any]], None]]:
    if quiet:
        yield lambda _o: None
        return
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    with Progress(TextColumn(label), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[last]}"),
                  TimeElapsedColumn(), TimeRemainingColumn()) as bar:
        task = bar.add_task(label, total=total, last="")

        def done(o: dict[str, Any]) -> None:
            what = "ERROR" if o.get("error") else ("COLLISION" if o.get("collision") else ("ok" if o.get("success") else "no goal"))
            bar.update(task, advance=1, last=f"{o['key']}: {what}")

        yield done


def _cmd_campaign(args: argparse.Namespace) -> int:
    from hil.campaign.campaign import CampaignConfig, rig_variants, run_campaign, stack_variants
    from hil.campaign.errors import CampaignError
    from hil.campaign.report import markdown_table, paired_markdown
    from hil.scenario import load_scenario, with_rig_vehicle

    sc = with_rig_vehicle(load_scenario(args.scenario), args.rig, args.vehicle)
    try:
        rigs = rig_variants(args.rig_variant)
        stacks = stack_variants(args.stack_variant)
    except CampaignError as exc:  # a bad argument: nothing has flown
        print(f"hil: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    out = args.out or Path("runs") / "campaign" / f"{sc.name}-seed{args.seed}-n{args.flights}"
    cfg = CampaignConfig(flights=args.flights, seed=args.seed, out_dir=out, workers=args.workers,
                         scheduler=args.scheduler, baselines=args.baselines,
                         end_after_goal_s=None if args.full_flights else END_AFTER_GOAL_S,
                         stack_command=shlex.split(args.stack_command) if args.stack_command else None,
                         rigs=rigs, stacks=stacks)
    n_total = args.flights * ((3 if args.baselines else 1) + len(rigs) + len(stacks))
    with progress_bar(n_total, f"campaign {sc.name}", args.quiet) as done:
        res = run_campaign(sc, cfg, on_done=done)
    print(markdown_table(res.table))
    if res.table.get("paired"):
        print(paired_markdown(res.table))
    print(f"{res.timing['flights']} flights in {res.timing['wall_time_s']:.0f} s "
          f"({res.timing['flights_per_minute']} flights/min); report: {res.files['campaign_md']}")
    main = res.table["variants"]["avoidance"]
    if main["harness_errors"] == main["flights"]:
        print("hil: every flight failed to run (see outcome.json in the flight folders)")
        return EXIT_HARNESS
    failed = []
    if args.max_collision_upper is not None and main["collision"]["ci_hi"] > args.max_collision_upper:
        failed.append(f"collision-rate upper bound {main['collision']['ci_hi']:.3f} > {args.max_collision_upper}")
    if args.min_goal_rate is not None and (main["goal"]["rate"] or 0.0) < args.min_goal_rate:
        failed.append(f"goal rate {main['goal']['rate']} < {args.min_goal_rate}")
    for f in failed:
        print(f"FAIL: {f}")
    return EXIT_FAILED if failed else EXIT_OK


def _cmd_faults(args: argparse.Namespace) -> int:
    from hil.campaign.matrix import matrix_cases, run_matrix
    from hil.campaign.matrix_report import matrix_markdown
    from hil.scenario import load_scenario

    sc = load_scenario(args.scenario)
    cases = matrix_cases(args.reduced)
    out = args.out or Path("runs") / "faults" / f"{sc.name}{'-reduced' if args.reduced else ''}-seed{args.seed}"
    with progress_bar(len(cases) * args.flights_per_case, f"fault matrix {sc.name}", args.quiet) as done:
        res = run_matrix(sc, cases=cases, flights_per_case=args.flights_per_case, seed=args.seed, out_dir=out,
                         workers=args.workers, scheduler=args.scheduler,
                         stack_command=shlex.split(args.stack_command) if args.stack_command else None, on_done=done)
    print(matrix_markdown(res.rows))
    print(f"report: {res.files['faults_md']}")
    if all(r["harness_errors"] and len(r["harness_errors"]) == r["flights"] for r in res.rows):
        return EXIT_HARNESS
    return EXIT_OK if res.passed else EXIT_FAILED


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=int, default=None, help="local worker processes (default: one per core)")
    p.add_argument("--scheduler", default=None, help="Dask distributed scheduler address (tcp://HOST:PORT) instead of local workers")
    p.add_argument("--out", type=Path, default=None, help="output folder")
    p.add_argument("--seed", type=int, default=0, help="campaign seed: field i is a function of (seed, i)")
    p.add_argument("--stack-command", default=None, help="command line of the stack (default: python -m avoidance)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def register(sub: Any) -> None:
    c = sub.add_parser("campaign", help="N flights over randomized fields, with the two baselines: collision/success rates")
    c.add_argument("scenario", nargs="?", default="forest_25x25", help="base scenario (name or YAML path)")
    c.add_argument("--flights", type=int, default=20, help="fields to fly (per variant)")
    c.add_argument("--baselines", action=argparse.BooleanOptionalAction, default=True,
                   help="also fly the no-avoidance and oracle-depth baselines on the same fields")
    c.add_argument("--full-flights", action="store_true",
                   help=f"fly every mission to the end, landing included (default: a flight ends "
                        f"{END_AFTER_GOAL_S:.0f} s after it reached the goal, when its outcome is decided)")
    c.add_argument("--max-collision-upper", type=float, default=None, help="fail (exit 1) when the collision rate's 95 %% upper bound exceeds this")
    c.add_argument("--min-goal-rate", type=float, default=None, help="fail (exit 1) when the goal rate is below this")
    c.add_argument("--rig-variant", action="append", default=[], metavar="PRESET|FILE",
                   help="also fly the stack on this rig on the same fields (variant rig_<name>; repeatable)")
    c.add_argument("--stack-variant", action="append", default=[], metavar="NAME=COMMAND",
                   help="also fly this stack command line on the same fields (variant stack_<NAME>; repeatable), "
                        "compared field by field with the avoidance variant")
    from hil.cli import add_rig_vehicle_args

    add_rig_vehicle_args(c)
    _common(c)
    c.set_defaults(func=_cmd_campaign)

    f = sub.add_parser("faults", help="the fault-injection matrix (cameras x fault kinds, stack kill/hang)")
    f.add_argument("scenario", nargs="?", default="forest_25x25", help="base scenario")
    f.add_argument("--reduced", action="store_true", help="the reduced matrix CI runs (nominal, left/off, both/off, kill)")
    f.add_argument("--flights-per-case", type=int, default=1)
    _common(f)
    f.set_defaults(func=_cmd_faults)
