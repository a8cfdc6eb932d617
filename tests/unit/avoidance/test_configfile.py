"""The stack's config and calibration files fail as the harness's do: ``FILE: key.path: ...``.

The test of unreadable files covers both sides' loaders.

avoidance.configfile is the stack's copy of vehicle.config's loader (the stack may not import
vehicle/); the last test holds the two to the same message for the same mistake.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

import pytest
from pydantic import ValidationError

from avoidance import configfile
from avoidance.calibration import RigCalibration, load_calibration
from avoidance.config import StackConfig, load_config
from avoidance.errors import CalibrationError, ConfigError
from hil.acceptance.profile import AcceptanceProfileError, load_profile
from hil.autopilot.config import AutopilotConfig
from hil.autopilot.errors import AutopilotConfigError
from hil.errors import ScenarioError
from hil.scenario import load_scenario
from vehicle import config as vehicle_config
from vehicle.errors import ConfigError as VehicleConfigError
from vehicle.worlds import WorldSpec


def _line(err: BaseException, prefix: str) -> str:
    lines = str(err).splitlines()
    line = next((ln for ln in lines if ln.startswith(prefix)), None)
    assert line is not None, lines
    return line


def _config_error_line(tmp_path: Path, text: str, key: str) -> str:
    """The line of load_config's error about ``key`` for a config file holding ``text``."""
    bad = tmp_path / "c.yaml"
    bad.write_text(text)
    with pytest.raises(ConfigError) as e:
        load_config(bad)
    return _line(e.value, f"{bad}: {key}: ")


def test_config_unknown_key_lists_the_keys_of_its_block(tmp_path: Path) -> None:
    line = _config_error_line(tmp_path, "avoid: {d_c_m: 2.0, v_maxx: 3}\n", "avoid.v_maxx")
    assert ": avoid.v_maxx: unknown key; expected one of: " in line, line
    assert "v_max_mps" in line.split("expected one of: ")[1].split(", "), line
    assert line.endswith("(got 3)")


def test_config_wrong_value_says_what_was_expected(tmp_path: Path) -> None:
    line = _config_error_line(tmp_path, "mavlink: {source_component: lots}\n", "mavlink.source_component")
    assert re.search(r"valid integer.*\(got 'lots'\)$", line), line


def test_calibration_errors_name_file_and_key(tmp_path: Path) -> None:
    p = tmp_path / "rig.yaml"
    RigCalibration.symmetric().to_yaml(p)
    p.write_text(p.read_text().replace("hfov_deg: 82.0", "hfov_deg: -1", 1))
    with pytest.raises(CalibrationError) as e:
        load_calibration(p)
    line = _line(e.value, f"{p}: cameras.left.hfov_deg: ")
    assert "greater than" in line and line.endswith("(got -1)"), line


# Both sides' loaders: (load, its error, what it says of a file that does not exist). The
# harness's named files (scenarios, profiles) are looked up by name or path first.
LOADERS = [
    (load_config, ConfigError, "cannot read"),
    (load_calibration, CalibrationError, "cannot read"),
    (load_scenario, ScenarioError, "no such scenario file"),
    (load_profile, AcceptanceProfileError, "no such acceptance profile file"),
    (AutopilotConfig.from_yaml, AutopilotConfigError, "cannot read"),
    (WorldSpec.from_yaml, VehicleConfigError, "cannot read"),
]


@pytest.mark.parametrize(("load", "error", "missing"), LOADERS)
def test_unreadable_files_are_named(tmp_path: Path, load: Callable[[Path], object],
                                   error: type[Exception], missing: str) -> None:
    bad = tmp_path / "bad.yaml"
    with pytest.raises(error, match=re.escape(f"{bad}: {missing}")):
        load(bad)
    bad.write_text("a: [1\n")
    with pytest.raises(error, match=re.escape(f"{bad}: not valid YAML")):
        load(bad)
    bad.write_text("- 1\n")
    with pytest.raises(error, match=re.escape(f"{bad}: expected a mapping of keys at the top level, got list")):
        load(bad)


@pytest.mark.parametrize("data", [
    {"avoid": {"v_maxx": 3}},
    {"mavlink": {"source_component": "x"}, "stereo": {"bogus": [1, 2]}},
    {"nonsense": {"deep": 1}},
])
def test_stack_and_harness_format_the_same_error_the_same_way(data: dict[str, object]) -> None:
    with pytest.raises(ValidationError) as e:
        StackConfig.model_validate(data)
    ours = configfile.format_validation_error(e.value, "f.yaml", StackConfig, ("x",))
    theirs = vehicle_config.format_validation_error(e.value, "f.yaml", StackConfig, ("x",))
    assert ours == theirs
    assert all(ln.startswith("f.yaml: x.") for ln in ours.splitlines())


def test_config_weights_resolve_against_the_yaml_folder_and_a_missing_file_is_named(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "nets").mkdir()
    (tmp_path / "nets" / "w.pt").write_bytes(b"x")
    (tmp_path / "cfg").mkdir()
    cfg_file = tmp_path / "cfg" / "c.yaml"
    cfg_file.write_text("mono: {weights: ../nets/w.pt}\n")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)  # not the YAML's folder: the path must not depend on the cwd
    assert load_config(cfg_file).mono.weights == (tmp_path / "nets" / "w.pt").resolve()
    cfg_file.write_text("mono: {weights: ../nets/gone.pt}\n")
    with pytest.raises(ConfigError, match=r"c\.yaml: mono\.weights .*gone\.pt: no such file"):
        load_config(cfg_file)
