"""Running many independent flights: in this process, on local worker processes, or on Dask.

Each flight is a :class:`FlightJob` (plain data, picklable) handed to :func:`run_job` in a
worker. Local workers are a ``ProcessPoolExecutor`` with the ``spawn`` start method (PyBullet
and sockets do not survive ``fork``); ``scheduler`` sends the jobs to a Dask distributed
cluster instead (``dask.distributed.Client(address)``). Results come back in any order and are
returned in job order, so the outcome never depends on the executor: each flight is a function
of its job alone (lockstep).

Stopping a local run: SIGINT, SIGTERM or SIGHUP to the process that runs :func:`execute` stops
the flights (in this process: the flight's teardown stops its stack; on local workers: the pool's
queued jobs are cancelled and each worker is sent SIGTERM, on which it stops its stack and exits)
and raises :class:`~hil.errors.FlightsInterrupted`. A flight is finished once its
``outcome.json`` is there (written whole or not at all). A worker whose parent dies, even by
SIGKILL, gets SIGTERM (Linux: ``PR_SET_PDEATHSIG``; elsewhere a thread watches its parent).
A Ctrl-C at a terminal reaches the workers too: they leave it to the parent.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import sys
import threading
import time
import traceback
import uuid
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field
from multiprocessing import get_context
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np

from hil.campaign.errors import CampaignError
from hil.errors import FlightsInterrupted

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
    from hil.checks import contact_geometry, judge, left_field, path_ratio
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
            contact=None if record is None else contact_geometry(record),
            error=summary.get("error"),
            failures=failures,
            checks=checks,
            has_record=record is not None,
        )
    except Exception as exc:  # a harness bug in one flight must not lose the other N-1
        outcome.update(success=False, collision=False, goal_reached=False, time_to_goal_s=None,
                       min_clearance_m=None, sim_time_s=None, wall_time_s=None, real_time_factor=None,
                       stack_exit_code=None, trajectory_digest=None, left_field=None, path_ratio=None, contact=None,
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
        return [results[k] for k in keys]
    n = default_workers() if workers is None else int(workers)
    if n < 1:
        raise CampaignError(f"--workers must be at least 1, got {n}")
    try:
        with _signals_interrupt():
            if n == 1:
                for j in jobs:
                    done(run_job(j, fly_fn, extra_checks))
            else:
                _execute_pool(jobs, min(n, len(jobs)), fly_fn, extra_checks, done)
    except FlightsInterrupted:
        raise
    except KeyboardInterrupt as exc:
        signum = exc.signum if isinstance(exc, _Signalled) else signal.SIGINT
        raise FlightsInterrupted(signum, len(results), len(jobs)) from exc
    return [results[k] for k in keys]


# ------------------------------------------------------------------ stopping a local run
#: signals that stop a local run (SIGINT where it raises KeyboardInterrupt, the others where
#: they are at their default action, which would kill the process without any cleanup)
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
#: how long the workers have to stop their stacks (ManagedProcess.stop: SIGTERM, 1 s, SIGKILL,
#: the group gone) before they are killed
WORKER_STOP_WAIT_S = 10.0
#: how soon the process running the pool notices a signal
SIGNAL_POLL_S = 0.2


class _Signalled(KeyboardInterrupt):
    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


@contextlib.contextmanager
def _signals_interrupt() -> Iterator[None]:
    """While flights run here: SIGTERM and SIGHUP raise in the main thread as SIGINT does; the
    first signal only (more while the flights are being stopped do not cut that short)."""
    if threading.current_thread() is not threading.main_thread():
        yield  # signal handlers can only be set from the main thread
        return
    fired: list[int] = []

    def handler(signum: int, _frame: FrameType | None) -> None:
        if not fired:
            fired.append(signum)
            raise _Signalled(signum)

    old: dict[int, Any] = {}
    for s in STOP_SIGNALS:
        cur = signal.getsignal(s)
        if cur is signal.SIG_DFL or (s == signal.SIGINT and cur is signal.default_int_handler):
            old[s] = signal.signal(s, handler)
    try:
        yield
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)


def _execute_pool(
    jobs: Sequence[FlightJob],
    n: int,
    fly_fn: FlyFn | None,
    extra_checks: ChecksFn | None,
    done: Callable[[dict[str, Any]], None],
) -> None:
    pool = ProcessPoolExecutor(max_workers=n, mp_context=get_context("spawn"),
                               initializer=_worker_init, initargs=(os.getpid(),))
    try:
        pending: set[Future[dict[str, Any]]] = {pool.submit(run_job, j, fly_fn, extra_checks) for j in jobs}
        while pending:
            # a timed wait, not as_completed(): a signal the kernel hands to another thread
            # (the pool's, BLAS's) does not wake a main thread blocked on a lock; its handler
            # runs at the next bytecode this thread executes
            finished, pending = wait(pending, timeout=SIGNAL_POLL_S, return_when=FIRST_COMPLETED)
            for f in finished:
                done(f.result())
    except BaseException:  # a signal, a broken pool, on_done raising: the workers go too
        _stop_pool(pool)
        raise
    pool.shutdown(wait=True)


def _stop_pool(pool: ProcessPoolExecutor) -> None:
    """Cancel the queued jobs, SIGTERM every worker (each stops its stack and exits), wait for
    them; SIGKILL those still there after WORKER_STOP_WAIT_S."""
    # Python 3.11 has no ProcessPoolExecutor.terminate_workers() (3.14): the pool's processes
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        with contextlib.suppress(OSError, ValueError):
            p.terminate()
    deadline = time.monotonic() + WORKER_STOP_WAIT_S
    for p in procs:
        with contextlib.suppress(OSError, ValueError, AssertionError):
            p.join(max(0.0, deadline - time.monotonic()))
    for p in procs:
        with contextlib.suppress(OSError, ValueError, AssertionError):
            if p.is_alive():
                p.kill()
                p.join(2.0)


_PR_SET_PDEATHSIG = 1
_worker_stopping = threading.Lock()


def _worker_init(parent_pid: int) -> None:
    """Initializer of each local worker: SIGTERM stops its stack and ends it; SIGINT and SIGHUP
    are left to the parent (a Ctrl-C or a hangup reaches the whole process group: the parent
    then stops the workers); the worker gets SIGTERM when its parent dies, however it dies."""
    signal.signal(signal.SIGTERM, _worker_stop)
    for s in (signal.SIGINT, signal.SIGHUP):
        if signal.getsignal(s) is not signal.SIG_IGN:  # not SIG_IGN: the stack would inherit that
            signal.signal(s, _worker_ignore)
    # A Python handler runs in the main thread, when it next executes bytecode: not soon if the
    # kernel handed the signal to another thread while the main one waits in a blocking call
    # (a sleep, a socket read with a long timeout). The C handler also writes the signal's
    # number to the wakeup fd, whatever the thread: a thread of ours reads it and stops.
    r, w = os.pipe()
    os.set_blocking(w, False)
    signal.set_wakeup_fd(w, warn_on_full_buffer=False)
    threading.Thread(target=_watch_signals, args=(r,), name="hil-worker-signals", daemon=True).start()
    if not _parent_death_signal(signal.SIGTERM):
        threading.Thread(target=_watch_parent, args=(parent_pid,), name="hil-watch-parent", daemon=True).start()
    if os.getppid() != parent_pid:  # it died before the death signal was set up
        os.kill(os.getpid(), signal.SIGTERM)


def _parent_death_signal(signum: int) -> bool:
    """Linux: have the kernel send ``signum`` to this process when its parent dies (strictly:
    the parent's thread that started it, here the one in execute(): ``submit`` starts the
    workers; the pool's own thread would only with ``max_tasks_per_child``, not used)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        return int(libc.prctl(_PR_SET_PDEATHSIG, int(signum), 0, 0, 0)) == 0
    except (OSError, AttributeError):
        return False


def _watch_parent(parent_pid: int) -> None:
    while os.getppid() == parent_pid:
        time.sleep(0.5)
    os.kill(os.getpid(), signal.SIGTERM)


def _watch_signals(fd: int) -> None:
    while data := os.read(fd, 64):
        if int(signal.SIGTERM) in data:
            _worker_stop(signal.SIGTERM, None)


def _worker_ignore(_signum: int, _frame: FrameType | None) -> None:
    pass


def _worker_stop(signum: int, _frame: FrameType | None) -> None:
    """Stop the processes this worker started (a stack has a session of its own: no signal
    sent here reaches it; a render worker ends on its closed pipe) and exit now, whatever the
    worker was doing: its flight is unfinished (no outcome.json) and the parent is not waiting
    for it. Runs once, in the main thread (the handler) or in the signal thread."""
    if not _worker_stopping.acquire(blocking=False):
        return
    try:
        proc_mod = sys.modules.get("hil.process")  # not imported: nothing was started
        if proc_mod is not None:
            proc_mod.stop_all(timeout_s=1.0)
    finally:
        os._exit(128 + signum)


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
