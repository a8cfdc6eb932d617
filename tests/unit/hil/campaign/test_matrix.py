"""Fault-matrix definitions and its checks (pure functions of a record)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from kinematic import kinematic_fly

from hil.campaign.matrix import (
    FAULT_AT_S,
    FAULT_DURATION_S,
    REDUCED_CASES,
    check_no_crash,
    check_refinement_resumes,
    check_stops,
    matrix_cases,
    run_matrix,
)
from hil.record import CommandTrack, FlightRecord, FrameSets, ValueSeries
from hil.record.record import Event
from hil.scenario import load_scenario

FAULT = {"at_s": 2.0, "duration_s": 1.0, "target": "both", "kind": "off"}


def _record(cmd_t_s: list[float], cmd_v: list[float], scale_t_s: list[float] | None = None,
            scale: list[float] | None = None, events: list[Event] | None = None, end_s: float = 5.0) -> FlightRecord:
    n = len(cmd_t_s)
    t = (np.arange(0, end_s + 1e-9, 0.1) * 1e9).astype(np.int64)
    ct = (np.asarray(cmd_t_s) * 1e9).astype(np.int64)
    v = np.zeros((n, 3))
    v[:, 0] = cmd_v
    values = {}
    if scale_t_s is not None and scale is not None:
        values["scale_s"] = ValueSeries((np.asarray(scale_t_s) * 1e9).astype(np.int64), np.asarray(scale, dtype=float))
    z = np.zeros((len(t), 3))
    return FlightRecord(
        t_ns=t, truth_position_enu=z, truth_velocity_enu=z, truth_quat_xyzw=np.tile([0, 0, 0, 1.0], (len(t), 1)),
        est_position_ned=z, est_velocity_ned=z, est_yaw_ned_rad=np.zeros(len(t)), min_clearance_m=np.ones(len(t)),
        commands=CommandTrack(ct, ct, v, np.zeros(n), np.zeros(n), np.zeros(n, dtype=np.int64), np.ones(n, dtype=np.int64)),
        values=values, events=events or [], collisions=[],
        frames=FrameSets(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), []), summary={"stack_exit_code": 0},
    )


def test_matrix_shape() -> None:
    cases = matrix_cases()
    names = [c.name for c in cases]
    assert len(cases) == 1 + 3 * 6 + 2 and len(set(names)) == len(names)
    assert {"left/off", "right/desync", "both/intermittent", "stack/kill_stack", "stack/hang_stack"} <= set(names)
    both_off = next(c for c in cases if c.name == "both/off")
    assert "stops" in both_off.expectations and "nominal_margin" not in both_off.expectations
    left = next(c for c in cases if c.name == "left/garbage")
    assert "nominal_margin" in left.expectations and "stops" not in left.expectations
    assert next(c for c in cases if c.name == "stack/kill_stack").expectations == ("failsafe",)
    assert [c.name for c in matrix_cases(reduced=True)] == list(REDUCED_CASES)
    sc = both_off.scenario(load_scenario("forest_25x25"))
    assert sc.faults[-1].kind == "off" and sc.faults[-1].at_s == FAULT_AT_S and sc.faults[-1].duration_s == FAULT_DURATION_S


def test_check_stops() -> None:
    ts = [round(0.1 * i, 1) for i in range(40)]
    good = [1.0 if t < 2.3 else (0.0 if t < 3.0 else 1.0) for t in ts]
    assert check_stops(_record(ts, good), FAULT) == []
    late = [1.0 if t < 2.7 else (0.0 if t < 3.0 else 1.0) for t in ts]
    assert "later than 0.50 s" in check_stops(_record(ts, late), FAULT)[0]
    never = [1.0] * len(ts)
    assert "never fell" in check_stops(_record(ts, never), FAULT)[0]
    restart = [1.0 if t < 2.3 else (0.0 if t < 2.5 else 0.8) for t in ts]
    assert "while both cameras were still lost" in check_stops(_record(ts, restart), FAULT)[0]


def test_check_refinement_resumes() -> None:
    ts = [0.1 * i for i in range(40)]
    held = [1.0 if t < 2.0 else 1.1 for t in ts]
    assert "did not change" in check_refinement_resumes(_record(ts, [1.0] * 40, ts, held), FAULT)[0]
    moving = [1.0 + 0.01 * i for i in range(40)]
    assert check_refinement_resumes(_record(ts, [1.0] * 40, ts, moving), FAULT) == []
    assert "before the fault cleared" in check_refinement_resumes(_record(ts[:20], [1.0] * 20, ts, moving, end_s=2.5), FAULT)[0]


def test_check_no_crash() -> None:
    rec = _record([0.0], [0.0])
    assert check_no_crash(rec, "all fine\n") == []
    assert "traceback" in check_no_crash(rec, "x\nTraceback (most recent call last):\n  ...\nValueError: boom\n")[0]
    died = _record([0.0], [0.0], events=[Event(1_500_000_000, "stack_exit", "stack is gone (exit code 1)")])
    died.summary["stack_exit_code"] = 1
    fails = check_no_crash(died, "")
    assert any("t=1.50 s" in f for f in fails) and any("exit code 1 (a crash)" in f for f in fails)
    done = _record([0.0], [0.0], events=[Event(9_000_000_000, "stack_lost", "the stack closed the frame connection"),
                                         Event(9_000_000_000, "stack_exit", "stack is gone (exit code None)")])
    assert check_no_crash(done, "") == []  # mission complete: it closed the stream and exited 0
    ended = _record([0.0], [0.0])
    ended.summary["stack_exit_code"] = 9  # STREAM_ENDED after the harness stopped the flight
    assert check_no_crash(ended, "") == []
    ended.summary["stack_exit_code"] = -11
    assert "a crash" in check_no_crash(ended, "")[0]


def test_reduced_matrix_runs_and_judges(tmp_path: Path) -> None:
    base = load_scenario("forest_25x25")
    res = run_matrix(base, reduced=True, out_dir=tmp_path, workers=1, fly_fn=kinematic_fly)
    rows = {r["case"]: r for r in res.rows}
    assert set(rows) == set(REDUCED_CASES)
    assert rows["both/off"]["expectations"]["stops"]["passed"], rows["both/off"]
    assert rows["left/off"]["expectations"]["nominal_margin"]["passed"]
    assert rows["left/off"]["expectations"]["refinement_resumes"]["passed"], rows["left/off"]
    assert rows["stack/kill_stack"]["expectations"]["failsafe"]["passed"], rows["stack/kill_stack"]
    assert res.passed
    data = json.loads((tmp_path / "faults.json").read_text())
    assert data["passed"] is True and len(data["rows"]) == 4
    assert (tmp_path / "faults.png").stat().st_size > 1000
    assert "| both/off | 1 |" in (tmp_path / "faults.md").read_text()


@pytest.mark.parametrize("bad_case", ["both/off"])
def test_matrix_catches_a_stack_that_keeps_flying(tmp_path: Path, bad_case: str) -> None:
    """Same field, a fault the stand-in ignores (it only reacts to the timeline it sees): drop the
    fault from what the flight sees but keep it in the case: the stop check must fail."""
    base = load_scenario("forest_25x25")

    def blind_fly(sc, opt):  # type: ignore[no-untyped-def]
        return kinematic_fly(sc.model_copy(update={"faults": []}), opt)

    res = run_matrix(base, cases=[c for c in matrix_cases() if c.name == bad_case], out_dir=tmp_path, workers=1,
                     fly_fn=blind_fly)
    row = res.rows[0]
    assert not row["passed"] and not row["expectations"]["stops"]["passed"]
    assert "later than 0.50 s" in row["expectations"]["stops"]["failures"][0]  # it only stopped at the goal
