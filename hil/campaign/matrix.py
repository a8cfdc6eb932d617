"""The fault-injection matrix: every camera fault on every camera set, and the process faults.

Cases (data, :func:`matrix_cases`): ``nominal`` (no fault, the reference), then
{left, right, both} × {off, stuck, garbage, delayed, intermittent, desync}, then
``stack/kill_stack`` and ``stack/hang_stack``. Each case is the base scenario (default
``forest_25x25``) with one fault in its timeline: onset ``FAULT_AT_S`` (cruise, well after
take-off), cleared after ``FAULT_DURATION_S`` (camera faults; process faults are permanent).
Every case flies ``flights_per_case`` fields (the campaign's field draws, so case ``i`` and
nominal ``i`` fly the same field).

Expected behaviour, each a pure function of the record (and the stack's log text):

* ``no_crash`` (every camera case): see :func:`check_no_crash` (no traceback, no exit by an
  uncaught exception or a foreign signal, no error exit while the flight was going).
* ``stops`` (both cameras *lost*: off, stuck, garbage, the kinds the stack must detect as
  dropouts): a setpoint with ``|v| <= STOP_SPEED_MPS`` is applied within ``STOP_WITHIN_S`` of
  sim time after the onset, the commanded speed stays below it until the fault clears, and
  nothing is hit.
* ``nominal_margin`` (one camera lost: left/right × every kind): the case's collision rate is at
  most nominal's + ``ONE_CAMERA_MARGIN`` (stated margin; with few flights per case this is a
  coarse bound, the full matrix uses more).
* ``refinement_resumes`` (every camera case): ``scale_s`` takes at least two distinct values
  after the fault clears (the refinement updates again).
* ``failsafe`` (kill/hang): hil.checks.check_failsafe within COM_OF_LOSS_T (+ one frame period:
  the harness notices a dead stack at its next frame gate) and the vehicle lands.
"""

from __future__ import annotations

import signal
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hil.campaign.errors import CampaignError
from hil.campaign.execute import FlightJob, FlyFn, execute
from hil.campaign.fields import FieldJitter, draw_field
from hil.campaign.stats import Rate
from hil.checks import check_collision, check_failsafe
from hil.scenario import Fault, Scenario

CAMERA_TARGETS = ("left", "right", "both")
CAMERA_KINDS = ("off", "stuck", "garbage", "delayed", "intermittent", "desync")
LOST_KINDS = ("off", "stuck", "garbage")
PROCESS_KINDS = ("kill_stack", "hang_stack")
FAULT_AT_S = 5.0
FAULT_DURATION_S = 3.0
STOP_WITHIN_S = 0.5
STOP_SPEED_MPS = 0.05
ONE_CAMERA_MARGIN = 0.10
COM_OF_LOSS_T_S = 1.0  # hil.autopilot.params default
HANG_WATCHDOG_S = 5.0  # the runner's wall-clock watchdog in hang cases (30 s otherwise)
FAULT_PARAMS: dict[str, dict[str, Any]] = {
    "delayed": {"delay_ms": 300.0},
    "intermittent": {"drop_rate": 0.5},
    "desync": {"skew_ms": 50.0},
    "garbage": {"garbage": "noise"},
}
#: the reduced matrix CI runs: one case of each expected behaviour
REDUCED_CASES = ("nominal", "left/off", "both/off", "stack/kill_stack")


@dataclass(frozen=True)
class FaultCase:
    name: str  # "left/off", "stack/kill_stack", "nominal"
    target: str | None
    kind: str | None
    expectations: tuple[str, ...]
    fault: dict[str, Any] | None = None

    def scenario(self, base: Scenario) -> Scenario:
        if self.fault is None:
            return base
        return base.model_copy(update={"faults": [*base.faults, Fault.model_validate(self.fault)],
                                       "stop_on_collision": True})


def matrix_cases(reduced: bool = False) -> list[FaultCase]:
    cases = [FaultCase("nominal", None, None, ("no_crash",))]
    for target in CAMERA_TARGETS:
        for kind in CAMERA_KINDS:
            exp = ["no_crash", "refinement_resumes"]
            if target == "both" and kind in LOST_KINDS:
                exp.append("stops")
            if target != "both":
                exp.append("nominal_margin")
            fault = {"at_s": FAULT_AT_S, "duration_s": FAULT_DURATION_S, "target": target, "kind": kind,
                     **FAULT_PARAMS.get(kind, {})}
            cases.append(FaultCase(f"{target}/{kind}", target, kind, tuple(exp), fault))
    for kind in PROCESS_KINDS:
        cases.append(FaultCase(f"stack/{kind}", "stack", kind, ("failsafe",),
                               {"at_s": FAULT_AT_S, "target": "stack", "kind": kind}))
    if reduced:
        cases = [c for c in cases if c.name in REDUCED_CASES]
    return cases


# ------------------------------------------------------------------------- checks (pure)

TRACEBACK_MARK = "Traceback (most recent call last)"


#: exit status of an uncaught Python exception (the stack's ExitCode.INTERNAL)
CRASH_EXIT_CODES = (1,)


def check_no_crash(record: Any, stack_log: str = "") -> list[str]:
    """The stack did not crash: no Python traceback in its log, no exit by an uncaught exception
    (status 1) or by a signal other than the harness' own SIGTERM at teardown, and it did not quit
    with an error status while the flight was still going. The stack's documented exit statuses at
    the end of the stream (e.g. 9, stream ended after a collision stopped the flight) are not
    crashes: what led there is judged by the other checks."""
    out: list[str] = []
    code = record.summary.get("stack_exit_code")
    for e in record.events:
        if e.kind == "stack_hung" or (e.kind in ("stack_exit", "stack_lost") and code != 0):
            # a stack that finished its mission closes the connection and exits 0: not a crash
            out.append(f"stack lost during the flight at t={e.t_ns / 1e9:.2f} s: {e.text}")
            break
    if code is not None and (int(code) in CRASH_EXIT_CODES or (int(code) < 0 and int(code) != -int(signal.SIGTERM))):
        out.append(f"stack exit code {code} (a crash)")
    if TRACEBACK_MARK in stack_log:
        line = stack_log[stack_log.index(TRACEBACK_MARK):].strip().splitlines()[-1:] or [""]
        out.append(f"traceback in the stack log ({line[0][:160]})")
    return out


def _fault_window_ns(fault: dict[str, Any]) -> tuple[int, int | None]:
    t0 = round(float(fault["at_s"]) * 1e9)
    dur = fault.get("duration_s")
    return t0, None if dur is None else t0 + round(float(dur) * 1e9)


def check_stops(record: Any, fault: dict[str, Any], within_s: float = STOP_WITHIN_S,
                speed_mps: float = STOP_SPEED_MPS) -> list[str]:
    """Both cameras lost: commanded velocity reaches zero within ``within_s`` and stays there."""
    t0, t1 = _fault_window_ns(fault)
    cmds = record.commands
    if len(record.t_ns) and int(record.t_ns[-1]) < t0:
        return [f"the flight ended at {record.t_ns[-1] / 1e9:.2f} s, before the fault onset"]
    ta = np.asarray(cmds.t_applied_ns, dtype=np.int64)
    v = np.asarray(cmds.velocity_ned, dtype=float).reshape(-1, 3)
    speed = np.linalg.norm(np.nan_to_num(v, nan=0.0), axis=1)
    after = ta >= t0
    stopped = np.nonzero(after & (speed <= speed_mps))[0]
    out: list[str] = []
    if len(stopped) == 0:
        out.append(f"commanded speed never fell to {speed_mps} m/s after the onset at {t0 / 1e9:.2f} s")
    else:
        dt = (int(ta[stopped[0]]) - t0) / 1e9
        if dt > within_s:
            out.append(f"commanded speed reached zero {dt:.2f} s after the onset, later than {within_s:.2f} s")
        t_stop = int(ta[stopped[0]])
        end = t1 if t1 is not None else np.iinfo(np.int64).max
        moving = np.nonzero((ta > t_stop) & (ta < end) & (speed > speed_mps))[0]
        if len(moving):
            k = moving[0]
            out.append(f"commanded {speed[k]:.2f} m/s at {ta[k] / 1e9:.2f} s while both cameras were still lost")
    return out + check_collision(record)


def check_refinement_resumes(record: Any, fault: dict[str, Any]) -> list[str]:
    """After the fault clears, the refinement's scale ``scale_s`` updates again."""
    _t0, t1 = _fault_window_ns(fault)
    if t1 is None:
        return []
    s = record.value("scale_s")
    after = np.asarray(s.value, dtype=float)[np.asarray(s.t_ns) > t1]
    after = after[np.isfinite(after)]
    if len(record.t_ns) and int(record.t_ns[-1]) <= t1:
        return [f"the flight ended at {record.t_ns[-1] / 1e9:.2f} s, before the fault cleared at {t1 / 1e9:.2f} s"]
    if len(np.unique(after)) < 2:
        return [f"scale_s did not change after the fault cleared at {t1 / 1e9:.2f} s ({len(after)} values)"]
    return []


def check_process_failsafe(record: Any, com_of_loss_t_s: float = COM_OF_LOSS_T_S, frame_period_s: float = 0.1) -> list[str]:
    """The stack killed or hung: the offboard-loss failsafe acts within COM_OF_LOSS_T and it lands."""
    return check_failsafe(record, within_s=com_of_loss_t_s + frame_period_s)


def case_checks(case: FaultCase, record: Any, stack_log: str, frame_period_s: float) -> dict[str, list[str]]:
    """The per-flight expected behaviours of one case (``nominal_margin`` is judged across flights)."""
    if record is None:
        return {e: ["no record of the flight"] for e in case.expectations if e != "nominal_margin"}
    out: dict[str, list[str]] = {}
    for e in case.expectations:
        if e == "no_crash":
            out[e] = check_no_crash(record, stack_log)
        elif e == "stops":
            assert case.fault is not None
            out[e] = check_stops(record, case.fault)
        elif e == "refinement_resumes":
            assert case.fault is not None
            out[e] = check_refinement_resumes(record, case.fault)
        elif e == "failsafe":
            out[e] = check_process_failsafe(record, frame_period_s=frame_period_s)
    return out


@dataclass(frozen=True)
class CaseChecks:
    """Picklable per-flight checker handed to the workers."""

    cases: dict[str, FaultCase]

    def __call__(self, job: FlightJob, sc: Scenario, record: Any, summary: dict[str, Any]) -> dict[str, list[str]]:
        case = self.cases[job.group]
        log_path = Path(job.out_dir) / "stack.log"
        log = log_path.read_text(errors="replace") if log_path.exists() else ""
        return case_checks(case, record, log, sc.frame_period_ns / 1e9)


# ------------------------------------------------------------------------- running

@dataclass
class MatrixResult:
    rows: list[dict[str, Any]]
    outcomes: list[dict[str, Any]]
    out_dir: Path
    files: dict[str, Path] = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return all(r["passed"] for r in self.rows)


def build_matrix_jobs(base: Scenario, cases: list[FaultCase], flights_per_case: int, seed: int,
                      out: Path, stack_command: list[str] | None) -> list[FlightJob]:
    fields = [draw_field(base, seed, i, FieldJitter()) for i in range(flights_per_case)]
    jobs = []
    for case in cases:
        for f in fields:
            sc = case.scenario(f.scenario)
            d = out / "cases" / case.name.replace("/", "__") / f"{f.index:04d}"
            jobs.append(FlightJob(
                key=f"{case.name}/{f.index:04d}", group=case.name, index=f.index, seed=f.seed,
                scenario=sc.model_dump(mode="json"), out_dir=str(d), world_digest=f.world_digest,
                factors=f.factors, stack_command=stack_command,
                frame_timeout_s=HANG_WATCHDOG_S if case.kind == "hang_stack" else 30.0,
            ))
    return jobs


def matrix_rows(cases: list[FaultCase], outcomes: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per case: collision rate, each expected behaviour (flights passing / total), verdict."""
    by_case: dict[str, list[dict[str, Any]]] = {c.name: [] for c in cases}
    for o in outcomes:
        by_case[o["group"]].append(o)
    nominal = by_case.get("nominal", [])
    nominal_rate = (sum(bool(o.get("collision")) for o in nominal) / len(nominal)) if nominal else None
    rows = []
    for c in cases:
        outs = by_case[c.name]
        flown = [o for o in outs if not o.get("error")]
        coll = Rate.of(sum(bool(o.get("collision")) for o in flown), len(flown))
        exp: dict[str, dict[str, Any]] = {}
        for e in c.expectations:
            if e == "nominal_margin":
                if nominal_rate is None:
                    fails = ["no nominal case in this matrix to compare with"]
                elif coll.n and coll.value > nominal_rate + ONE_CAMERA_MARGIN:
                    fails = [f"collision rate {coll.value:.2f} above nominal {nominal_rate:.2f} + {ONE_CAMERA_MARGIN}"]
                else:
                    fails = []
                exp[e] = {"passed": not fails, "flights_ok": None, "failures": fails}
                continue
            per = [(o["index"], o.get("checks", {}).get(e, ["flight did not run: " + str(o.get("error"))]))
                   for o in outs]
            bad = [f"field {i}: {'; '.join(f)}" for i, f in per if f]
            exp[e] = {"passed": not bad, "flights_ok": f"{len(per) - len(bad)}/{len(per)}", "failures": bad}
        errors = [f"field {o['index']}: {o['error']}" for o in outs if o.get("error")]
        rows.append({
            "case": c.name, "target": c.target, "kind": c.kind, "flights": len(outs),
            "collision": coll.as_dict(), "goal": sum(bool(o.get("goal_reached")) for o in flown),
            "expectations": exp, "harness_errors": errors,
            "passed": not errors and all(x["passed"] for x in exp.values()),
        })
    return rows


def run_matrix(
    base: Scenario,
    *,
    reduced: bool = False,
    cases: list[FaultCase] | None = None,
    flights_per_case: int = 1,
    seed: int = 0,
    out_dir: Path = Path("runs/faults"),
    workers: int | None = None,
    scheduler: str | None = None,
    stack_command: list[str] | None = None,
    fly_fn: FlyFn | None = None,
    on_done: Callable[[dict[str, Any]], None] | None = None,
) -> MatrixResult:
    if flights_per_case < 1:
        raise CampaignError(f"--flights-per-case must be at least 1, got {flights_per_case}")
    cs = cases if cases is not None else matrix_cases(reduced)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    jobs = build_matrix_jobs(base, cs, flights_per_case, seed, out, stack_command)
    outcomes = execute(jobs, workers=workers, scheduler=scheduler, fly_fn=fly_fn,
                       extra_checks=CaseChecks({c.name: c for c in cs}), on_done=on_done)
    rows = matrix_rows(cs, outcomes)
    from hil.campaign.matrix_report import write_matrix_outputs

    res = MatrixResult(rows=rows, outcomes=outcomes, out_dir=out)
    res.files = write_matrix_outputs(base, rows, out, flights_per_case=flights_per_case, seed=seed)
    return res
