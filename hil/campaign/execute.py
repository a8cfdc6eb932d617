"""Running many independent flights: in this process, on local worker processes, or on Dask.

Each flight is a :class:`FlightJob` (plain data, picklable) handed to :func:`run_job` in a
worker. Local workers are a ``ProcessPoolExecutor`` with the ``spawn`` start method (PyBullet
and sockets do not survive ``fork``); ``scheduler`` sends the jobs to a Dask distributed
cluster instead (``dask.distributed.Client(address)``). Results come back in any order and are
returned in job order, so the outcome never depends on the executor: each flight is a function
of its job alone (lockstep).
"""

from __future__ import annotations

import json
import os
import shutil
import traceback
import uuid
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from hil.campaign.errors import CampaignError

#: ``fly(scenario, options) -> FlightResult``; the product always uses hil.runner.fly.
FlyFn = Callable[[Any, Any], Any]
#: ``extra_checks(job, scenario, record, summary) -> {check name: failures}``
ChecksFn = Callable[["FlightJob", Any, Any, dict[str, Any]], dict[str, list[str]]]


@dataclass(frozen=True)
class FlightJob:
    """One flight of a campaign or matrix."""

    key: str  # unique within the run, e.g. "avoidance/0007"
    group: str  # variant or matrix case
    index: int
    seed: int
    scenario: dict[str, Any]  # Scenario.model_dump(mode="json")
    out_dir: str
    world_digest: str = ""
    factors: dict[str, float] = field(default_factory=dict)
    stack_command: list[str] | None = None
    record_bag: bool = True
    frame_timeout_s: float = 30.0  # the runner's wall-clock watchdog for a hung stack
    end_after_goal_s: float | None = None  # see FlightOptions.end_after_goal_s


def write_text_atomic(path: Path, text: str) -> None:
    """Write a file whole or not at all (a temporary file beside it, renamed over it): a run
    stopped while it writes never leaves a half-written record."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _finite_min(a: Any) -> float | None:
    x = np.asarray(a, dtype=float)
    x = x[np.isfinite(x)]
    return None if len(x) == 0 else float(x.min())


def run_job(job: FlightJob, fly_fn: FlyFn | None = None, extra_checks: ChecksFn | None = None) -> dict[str, Any]:
    """Fly one job and return its outcome (plain JSON-able dict); never raises for a bad flight."""
    from hil.checks import judge, left_field, path_ratio
    from hil.runner import FlightOptions, fly
    from hil.scenario import scenario_from_dict, world_spec

    fly_one: FlyFn = fly if fly_fn is None else fly_fn
    out = Path(job.out_dir)
    if out.exists():  # a rerun into the same folder starts from a clean flight folder
        shutil.rmtree(out)
    out.mkdir(parents=True)
    outcome: dict[str, Any] = {
        "key": job.key, "group": job.group, "index": job.index, "seed": job.seed,
        "world_digest": job.world_digest, "factors": dict(job.factors), "out_dir": str(out),
    }
    try:
        sc = scenario_from_dict(job.scenario, f"{job.key}")
        opts = FlightOptions(out_dir=out, seed=job.seed, stack_command=job.stack_command,
                             record_images=False, record_bag=job.record_bag,
                             frame_timeout_s=job.frame_timeout_s, end_after_goal_s=job.end_after_goal_s)
        result = fly_one(sc, opts)
        summary = dict(result.summary)
        record = result.record
        failures = judge(sc, record, summary)
        checks: dict[str, list[str]] = {}
        if extra_checks is not None:
            checks = extra_checks(job, sc, record, summary)
        outcome.update(
            success=bool(summary.get("success")),
            collision=bool(summary.get("collision")),
            goal_reached=bool(summary.get("goal_reached")),
            time_to_goal_s=summary.get("time_to_goal_s"),
            min_clearance_m=None if record is None else _finite_min(record.min_clearance_m),
            sim_time_s=summary.get("sim_time_s"),
            wall_time_s=summary.get("wall_time_s"),
            real_time_factor=summary.get("real_time_factor"),
            stack_exit_code=summary.get("stack_exit_code"),
            trajectory_digest=summary.get("trajectory_digest"),
            left_field=None if record is None else left_field(record, tuple(world_spec(sc.world).size_m)),
            path_ratio=None if record is None else path_ratio(record),
            error=summary.get("error"),
            failures=failures,
            checks=checks,
            has_record=record is not None,
        )
    except Exception as exc:  # a harness bug in one flight must not lose the other N-1
        outcome.update(success=False, collision=False, goal_reached=False, time_to_goal_s=None,
                       min_clearance_m=None, sim_time_s=None, wall_time_s=None, real_time_factor=None,
                       stack_exit_code=None, trajectory_digest=None, left_field=None, path_ratio=None,
                       error=f"{type(exc).__name__}: {exc}", failures=[f"harness error: {exc}"], checks={},
                       has_record=False, traceback=traceback.format_exc())
    # written after the flight: the runner wants an empty (or earlier-report) folder;
    # outcome.json last: it says the flight finished
    write_text_atomic(out / "scenario.json", json.dumps(job.scenario, indent=2) + "\n")
    write_text_atomic(out / "outcome.json", json.dumps(outcome, indent=2, default=str) + "\n")
    return outcome


def default_workers() -> int:
    """One worker per core available to this process."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def execute(
    jobs: Sequence[FlightJob],
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    fly_fn: FlyFn | None = None,
    extra_checks: ChecksFn | None = None,
    on_done: Callable[[dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """Run every job; outcomes in job order. ``workers=1`` without a scheduler runs in-process."""
    if not jobs:
        return []
    keys = [j.key for j in jobs]
    if len(set(keys)) != len(keys):
        raise CampaignError("flight jobs must have unique keys")
    results: dict[str, dict[str, Any]] = {}

    def done(o: dict[str, Any]) -> None:
        results[o["key"]] = o
        if on_done is not None:
            on_done(o)

    if scheduler is not None:
        _execute_dask(jobs, scheduler, fly_fn, extra_checks, done)
    else:
        n = default_workers() if workers is None else int(workers)
        if n < 1:
            raise CampaignError(f"--workers must be at least 1, got {n}")
        if n == 1:
            for j in jobs:
                done(run_job(j, fly_fn, extra_checks))
        else:
            with ProcessPoolExecutor(max_workers=min(n, len(jobs)), mp_context=get_context("spawn")) as pool:
                futs: list[Future[dict[str, Any]]] = [pool.submit(run_job, j, fly_fn, extra_checks) for j in jobs]
                for f in as_completed(futs):
                    done(f.result())
    return [results[k] for k in keys]


def _execute_dask(
    jobs: Sequence[FlightJob],
    scheduler: str,
    fly_fn: FlyFn | None,
    extra_checks: ChecksFn | None,
    done: Callable[[dict[str, Any]], None],
) -> None:
    try:
        from distributed import Client
        from distributed import as_completed as dask_as_completed
    except ImportError as exc:  # pragma: no cover - dask[distributed] is a dependency
        raise CampaignError(f"--scheduler needs dask.distributed: {exc}") from exc
    try:
        client = Client(scheduler, timeout="20s")
    except (OSError, TimeoutError) as exc:
        raise CampaignError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from exc
    try:
        run_id = uuid.uuid4().hex[:12]  # task keys must not collide with an earlier run's cached results
        futs = [client.submit(run_job, j, fly_fn, extra_checks, key=f"hil-flight-{run_id}-{j.key}") for j in jobs]
        for f in dask_as_completed(futs):
            done(f.result())
    finally:
        client.close()


def job_dict(job: FlightJob) -> dict[str, Any]:
    return asdict(job)
