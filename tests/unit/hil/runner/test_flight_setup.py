"""A flight that cannot be set up, or whose stack dies before it connects, releases what it
had opened (sockets, tlog, the PyBullet client) and says why in its summary; fly() does not
raise for either."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import psutil
import pytest

import hil.record
import hil.runner.flight as flight_mod
from hil.errors import FrameTransportError, HilError
from hil.record import RecordError
from hil.runner import FlightOptions, fly
from hil.scenario import Scenario, load_scenario
from vehicle.sim import Simulation

#: the summary of a flight that flew (the runner's own list, read from a flight of nothing)
FULL_KEYS = set(flight_mod._summary(load_scenario("hover"), 0, flight_mod._Tally(), wall_s=1.0, error=None))


@pytest.fixture
def scenario() -> Scenario:
    return load_scenario("hover")


@pytest.fixture
def open_sims(monkeypatch: pytest.MonkeyPatch) -> Iterator[list[Simulation]]:
    """Every Simulation built while the test runs that has not been closed."""
    live: list[Simulation] = []
    init, close = Simulation.__init__, Simulation.close

    def tracked_init(self: Simulation, *a: Any, **k: Any) -> None:
        init(self, *a, **k)
        live.append(self)

    def tracked_close(self: Simulation) -> None:
        if self in live:
            live.remove(self)
        close(self)

    monkeypatch.setattr(Simulation, "__init__", tracked_init)
    monkeypatch.setattr(Simulation, "close", tracked_close)
    yield live


def _fds() -> set[str]:
    """This process's open files and sockets (by path or address)."""
    proc = psutil.Process()
    return {f.path for f in proc.open_files()} | {
        f"{c.type}:{c.laddr}" for c in proc.net_connections(kind="inet")
    }


def _raise(exc: Exception) -> Any:
    def f(*_a: Any, **_k: Any) -> Any:
        raise exc

    return f


# Each failure point is later than the one before: more has been opened when it fails.
FAILURE_POINTS = {
    "world": lambda mp: None,  # the scenario itself is broken (see the test)
    "calibration file": lambda mp: mp.setattr(
        "vehicle.rig.RigCalibration.to_yaml", _raise(OSError("disk full"))
    ),
    "frame server": lambda mp: mp.setattr(flight_mod, "FrameServer", _raise(FrameTransportError("no port"))),
    "recorder": lambda mp: mp.setattr(hil.record, "FlightRecorder", _raise(RecordError("bag refused"))),
}


@pytest.mark.parametrize("point", list(FAILURE_POINTS))
def test_a_setup_that_fails_half_way_releases_what_it_opened(
    point: str, scenario: Scenario, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, open_sims: list[Simulation]
) -> None:
    if point == "world":  # a scenario whose world block no longer validates
        scenario = scenario.model_copy(update={"world": {"preset": "no_such_world"}})
    else:
        FAILURE_POINTS[point](monkeypatch)
    before = _fds()
    res = fly(scenario, FlightOptions(out_dir=tmp_path / "out", mono="oracle"))
    err = res.summary["error"]
    assert err is not None and "cannot set up the flight" in err and scenario.name in err
    expected = {"world": "no_such_world", "calibration file": "disk full", "frame server": "no port",
                "recorder": "bag refused"}[point]
    assert expected in err
    assert set(res.summary) == FULL_KEYS
    assert not res.summary["success"] and res.summary["frames_sent"] == 0
    assert res.record is None
    assert _fds() <= before, "a socket or file of the half-built flight is still open"
    assert open_sims == [], "the half-built flight's PyBullet client was not disconnected"


def test_a_stack_that_dies_before_connecting_is_a_clear_error(
    scenario: Scenario, tmp_path: Path, open_sims: list[Simulation]
) -> None:
    crash = [sys.executable, "-c", "import sys; print('boom'); sys.exit(3)"]
    before = _fds()
    res = fly(scenario, FlightOptions(out_dir=tmp_path / "out", stack_command=crash, mono="oracle",
                                      record_images=False))
    s = res.summary
    assert s["error"] is not None and "exited before connecting" in s["error"]
    assert "exit code 3" in s["error"] and "stack.log" in s["error"]
    assert s["stack_exit_code"] == 3 and not s["success"]
    assert "boom" in (tmp_path / "out" / "stack.log").read_text()
    # the record is closed with the error in its summary
    assert res.record is not None and res.record.summary["error"] == s["error"]
    assert _fds() <= before
    assert open_sims == []


def test_a_folder_it_must_not_clear_is_refused_before_anything_is_built(
    scenario: Scenario, tmp_path: Path, open_sims: list[Simulation]
) -> None:
    out = tmp_path / "precious"
    out.mkdir()
    (out / "thesis.txt").write_text("keep me")
    with pytest.raises(HilError, match="holds no earlier flight report"):
        fly(scenario, FlightOptions(out_dir=out, mono="oracle"))
    assert (out / "thesis.txt").read_text() == "keep me"
    assert open_sims == []
