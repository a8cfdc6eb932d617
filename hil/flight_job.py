"""``hil fly``: load a scenario, fly it, judge it, write the report, print the summary."""

from __future__ import annotations

import json
import os
import shlex
from pathlib import Path

from hil.checks import judge
from hil.runner import FlightOptions, fly
from hil.scenario import DEFAULT_SCENARIO, Scenario, load_scenario, with_rig_vehicle

#: ``render: auto`` renders in a second process from this many pixels per camera: below it the
#: stack's work per frame is the larger and a third process only competes with it for the
#: cores (docs/benchmarks.md, "Rendering beside the physics")
PARALLEL_RENDER_MIN_PIXELS = 320 * 240


def parallel_render_wanted(render: str, sc: Scenario) -> bool:
    """``--render``: serial, parallel, or auto (parallel on 2+ cores for 320x240 or larger)."""
    if render not in ("auto", "serial", "parallel"):
        raise ValueError(f"render must be auto, serial or parallel, got {render!r}")
    if render != "auto":
        return render == "parallel"
    return (os.cpu_count() or 1) >= 2 and sc.rig.width * sc.rig.height >= PARALLEL_RENDER_MIN_PIXELS


def run_flight_job(
    *,
    scenario: str | None,
    seed: int | None,
    out: Path | None,
    stack_command: str | None = None,
    mono: str | None = None,
    realtime: bool = False,
    speed: float = 1.0,
    duration_s: float | None = None,
    images: bool = True,
    quiet: bool = False,
    rig: str | None = None,
    vehicle: str | None = None,
    render: str = "serial",
) -> int:
    sc = with_rig_vehicle(load_scenario(scenario or DEFAULT_SCENARIO), rig, vehicle)
    eff_seed = sc.seed if seed is None else seed
    out_dir = out or Path("runs") / "fly" / f"{sc.name}-seed{eff_seed}"
    opts = FlightOptions(
        out_dir=out_dir,
        seed=seed,
        stack_command=shlex.split(stack_command) if stack_command else None,
        mono=mono,
        realtime=realtime,
        speed=speed,
        duration_s=duration_s,
        record_images=images,
        parallel_render=parallel_render_wanted(render, sc),
    )
    if quiet:
        result = fly(sc, opts)
    else:
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        with Progress(
            TextColumn(f"flying {sc.name} (seed {eff_seed})"), BarColumn(), TimeElapsedColumn(), transient=True
        ) as bar:
            task = bar.add_task("fly", total=1.0)
            opts.progress = lambda frac: bar.update(task, completed=frac)
            result = fly(sc, opts)
    failures = judge(sc, result.record, result.summary)
    killed_on_purpose = any(f.kind in ("kill_stack", "hang_stack") for f in sc.faults)
    if result.record is not None and not sc.pass_criteria.expect_failsafe and not killed_on_purpose:
        # a stack that died in the air is a failure even where the vehicle, left to the
        # autopilot's failsafe, met the other criteria (hover: the goal is the start); a
        # scenario that kills or hangs the stack itself judges that by its own criteria
        from hil.campaign.matrix import check_no_crash

        log = out_dir / "stack.log"
        failures += check_no_crash(result.record, log.read_text(errors="replace") if log.exists() else "")
    if result.record is not None:
        from hil.report import format_summary, summarize, write_report

        result.record.summary.update(passed=not failures, failures=failures)
        summary = summarize(result.record)
        write_report(result.record, result.world, out_dir)
        if not quiet:
            print(format_summary(summary))
    else:
        summary = dict(result.summary, passed=False, failures=failures)
        (out_dir / "summary.json").write_text(json.dumps(summary, indent=2, default=str))
        if not quiet:
            print(json.dumps(summary, indent=2, default=str))
    if not quiet:
        verdict = "PASS" if not failures else "FAIL: " + "; ".join(failures)
        print(f"{verdict}\nreport: {out_dir}/index.html")
    return 0 if not failures else 1

