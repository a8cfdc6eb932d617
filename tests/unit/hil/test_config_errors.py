"""The harness side's config files all fail the same way: ``FILE: key.path: what was expected``.

Scenarios, acceptance profiles, the autopilot config and the vehicle's presets are read through
vehicle.config's one loader; each case below writes a file with one mistake and checks the
message names the file, the full key and what was expected there. Unreadable files, of both
sides, are tested in tests/unit/avoidance/test_configfile.py.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from hil.acceptance.profile import AcceptanceProfileError, load_profile
from hil.autopilot.config import AutopilotConfig
from hil.autopilot.errors import AutopilotConfigError
from hil.errors import ScenarioError
from hil.scenario import load_scenario
from vehicle.errors import ConfigError
from vehicle.rig import load_rig_preset
from vehicle.sim import SimConfig
from vehicle.worlds import WorldSpec

SCENARIO = "name: x\nworld: {preset: open}\n"
PROFILE = "name: p\nchecks:\n  - {name: a, scenario: hover, seeds: [0]}\n"

# (loader, error, file text, key the message must name, what it must say was expected)
CASES: list[tuple[Callable[[Path], Any], type[Exception], str, str, str]] = [
    (load_scenario, ScenarioError, SCENARIO + "pass_criteria: {no_colision: true}\n",
     "pass_criteria.no_colision", "expected one of: .*no_collision"),
    (load_scenario, ScenarioError, SCENARIO + "duration_s: soon\n",
     "duration_s", r"valid number.*\(got 'soon'\)"),
    (load_scenario, ScenarioError, "name: x\nworld: {preset: open, generator: {kind: forest, densty: 3}}\n",
     "world.generator.forest.densty", "expected one of: .*density_per_100m2"),
    (load_profile, AcceptanceProfileError, PROFILE.replace("seeds: [0]", "seeds: [0], treshold: 1"),
     "checks.0.treshold", "expected one of: .*thresholds"),
    (AutopilotConfig.from_yaml, AutopilotConfigError, "links: [{name: a, remote_port: many}]\n",
     "links.0.remote_port", r"valid integer.*\(got 'many'\)"),
    (load_rig_preset, ConfigError, "name: r\nhfov_deg: 82\ntotal_hfov_deg: 112\nbaseline: 0.1\n",
     "baseline", "expected one of: .*baseline_m"),
    (WorldSpec.from_yaml, ConfigError, "name: w\ngenerator: {kind: forest, radius_max_m: -1}\n",
     "generator.forest.radius_max_m", "greater than"),
    (SimConfig.from_yaml, ConfigError, "rig: {preset: sim, resolutoin: 160x120}\n",
     "rig.resolutoin", "expected one of: .*resolution"),
]


@pytest.mark.parametrize(("load", "error", "text", "key", "expected"), CASES,
                         ids=[f"{c[0].__qualname__}-{c[3]}" for c in CASES])
def test_a_mistake_names_file_key_and_expectation(tmp_path: Path, load: Callable[[Path], Any],
                                                  error: type[Exception], text: str, key: str,
                                                  expected: str) -> None:
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    with pytest.raises(error) as e:
        load(f)
    lines = str(e.value).splitlines()
    line = next((ln for ln in lines if ln.startswith(f"{f}: {key}: ")), None)
    assert line is not None, lines
    assert re.search(expected, line), line
