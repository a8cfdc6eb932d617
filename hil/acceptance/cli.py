"""``hil acceptance [PROFILE]`` (registered by hil.cli). Exit 0 only when every check passes."""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path
from typing import Any

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_HARNESS = 0, 1, 2, 3


def _cmd(args: argparse.Namespace) -> int:
    from hil.acceptance.profile import load_profile
    from hil.acceptance.suite import run_acceptance
    from hil.campaign.cli import progress_bar

    prof = load_profile(args.profile)
    pin = {k: (str(Path(v).resolve()) if Path(v).suffix in (".yaml", ".yml") else v)
           for k, v in (("rig", args.rig), ("vehicle", args.vehicle)) if v is not None}
    if pin:  # the command line's drone replaces the profile's; every check must still resolve
        from hil.acceptance.profile import check_scenario

        prof = prof.model_copy(update=pin)
        for chk in prof.checks:
            check_scenario(chk, rig=prof.rig, vehicle=prof.vehicle)
    out = args.out or Path("runs") / "acceptance" / prof.name
    n = sum(len(c.seeds) for c in prof.checks)
    with progress_bar(n, f"acceptance {prof.name}", args.quiet) as done:
        res = run_acceptance(prof, out_dir=out, stack_command=shlex.split(args.stack_command) if args.stack_command else None,
                             weights=args.weights, config=args.config, workers=args.workers, on_done=done)
    for c in res.checks:
        print(f"{'PASS' if c['passed'] else 'FAIL'}  {c['name']:22s} {c['flights'] - c['failed_flights']}/{c['flights']} flights passed")
        for o in res.outcomes:
            if o["group"] == c["name"]:
                for f in o.get("all_failures", []):
                    print(f"        seed {o['seed']}: {f}")
    print(f"{res.summary['verdict']}  stack {res.summary['stack_version']['version']}, harness {res.summary['harness_version']}; "
          f"report: {res.files['report_html']}  junit: {res.files['junit_xml']}")
    if res.harness_failed:
        return EXIT_HARNESS
    return EXIT_OK if res.passed else EXIT_FAILED


def register(sub: Any) -> None:
    p = sub.add_parser("acceptance", help="pre-flight acceptance suite: go / no-go for a stack build, weights and config")
    p.add_argument("profile", nargs="?", default=None, help="profile name in fixtures/acceptance or a YAML path (default: preflight)")
    p.add_argument("--stack-command", default=None, help="command line of the stack build (default: python -m avoidance)")
    p.add_argument("--weights", type=Path, default=None, help="CNN weights file passed to the stack as --weights (hashed in the report)")
    p.add_argument("--config", type=Path, default=None, help="stack config YAML passed as --config (hashed in the report)")
    p.add_argument("--workers", type=int, default=None, help="local worker processes (default: one per core)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default runs/acceptance/<profile>)")
    p.add_argument("--quiet", action="store_true")
    from hil.cli import add_rig_vehicle_args

    add_rig_vehicle_args(p)
    p.set_defaults(func=_cmd)
