"""``hil fly``: a stack that dies during the flight fails it, with the reason named, even where
the autopilot's failsafe leaves every other criterion met (hover: the goal is the start)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from hil.flight_job import run_flight_job

# the real stack, which dies (exit 1) the moment it enters the FLY phase: in the air, whatever
# the machine's speed
_DIES_IN_THE_AIR = (
    f"{sys.executable} -c \"import os, sys; import avoidance.app as a; enter = a.StackApp._enter; "
    "a.StackApp._enter = lambda self, ph, t: os._exit(1) if ph is a.Phase.FLY else enter(self, ph, t); "
    "from avoidance.__main__ import run; sys.exit(run())\""
)


def test_a_stack_that_dies_in_the_air_fails_the_flight_and_says_so(tmp_path: Path) -> None:
    out = tmp_path / "hover"
    code = run_flight_job(scenario="hover", seed=0, out=out, stack_command=_DIES_IN_THE_AIR, mono="oracle",
                          images=False, quiet=True)
    summary = json.loads((out / "summary.json").read_text())
    assert code == 1
    assert summary["stack_exit_code"] == 1
    assert any("stack" in f and "exit code 1" in f for f in summary["failures"]), summary["failures"]
