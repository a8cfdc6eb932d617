"""pytest plugin of the harness, registered through the ``pytest11`` entry point ``hil``.

Users write scenario tests with it::

    import pytest
    from hil.checks import check_collision, check_goal

    @pytest.mark.hil_flight
    def test_my_stack_in_the_forest(hil_fly):
        flight = hil_fly("forest_25x25", seed=3)
        assert check_collision(flight.record) == []
        assert check_goal(flight.record, within_s=60) == []

``hil_fly(scenario, **options)`` flies a scenario (a shipped name, a YAML path, or a dict) in
lockstep and returns the :class:`hil.runner.FlightResult`; every wait is in sim time. Its
report folder lies under pytest's ``tmp_path``. Options: ``seed``, ``stack_command`` (list),
``mono``, ``duration_s``, ``record_images``, ``frame_timeout_s`` (the wall-clock
watchdog that declares a silent stack hung) and any scenario key as ``overrides={...}``.
Command-line options: ``--hil-stack-command`` (the stack under test, default
``python -m avoidance``) and ``--hil-keep`` (copy each flight's report to ``runs/pytest/``).
"""

from __future__ import annotations

import shlex
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

MARKERS = {
    "hil_flight": "a closed-loop flight through the HIL harness",
    "hil_scenario(name)": "the scenario a hil_flight test flies",
}


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("hil", "wide-stereo HIL harness")
    group.addoption("--hil-stack-command", default=None, help="command line of the stack under test")
    group.addoption("--hil-keep", action="store_true", default=False, help="keep flight reports in runs/pytest/")


def pytest_configure(config: pytest.Config) -> None:
    for name, doc in MARKERS.items():
        config.addinivalue_line("markers", f"{name}: {doc}")


@pytest.fixture
def hil_fly(request: pytest.FixtureRequest, tmp_path: Path) -> Callable[..., Any]:
    """Fly a scenario and return its FlightResult (summary, record, world)."""
    from hil.runner import FlightOptions, fly
    from hil.scenario import Scenario, load_scenario, scenario_from_dict

    stack_cmd = request.config.getoption("--hil-stack-command")
    keep = bool(request.config.getoption("--hil-keep"))
    count = [0]

    def _fly(
        scenario: str | Path | dict[str, Any] | Scenario,
        *,
        seed: int | None = None,
        stack_command: list[str] | None = None,
        mono: str | None = None,
        duration_s: float | None = None,
        record_images: bool = False,
        frame_timeout_s: float = 30.0,
        overrides: dict[str, Any] | None = None,
    ) -> Any:
        if isinstance(scenario, Scenario):
            sc = scenario
        elif isinstance(scenario, dict):
            sc = scenario_from_dict(scenario)
        else:
            sc = load_scenario(scenario)
        if overrides:
            sc = scenario_from_dict({**sc.model_dump(), **overrides}, f"{sc.name} with overrides")
        count[0] += 1
        out = tmp_path / f"flight{count[0]}-{sc.name}"
        cmd = stack_command or (shlex.split(stack_cmd) if stack_cmd else None)
        result = fly(
            sc,
            FlightOptions(
                out_dir=out,
                seed=seed,
                stack_command=cmd,
                mono=mono,
                duration_s=duration_s,
                record_images=record_images,
                frame_timeout_s=frame_timeout_s,
            ),
        )
        if keep:
            dest = Path("runs") / "pytest" / request.node.name / out.name
            shutil.copytree(out, dest, dirs_exist_ok=True)
        return result

    return _fly


@pytest.fixture
def hil_scenario_flight(request: pytest.FixtureRequest, hil_fly: Callable[..., Any]) -> Any:
    """The flight of the scenario named by the test's ``@pytest.mark.hil_scenario(name)``."""
    marker = request.node.get_closest_marker("hil_scenario")
    if marker is None or not marker.args:
        raise pytest.UsageError("hil_scenario_flight needs @pytest.mark.hil_scenario('<name>')")
    return hil_fly(marker.args[0], **marker.kwargs)
