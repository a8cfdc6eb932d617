"""Acceptance suite: profile validation, provenance, JUnit/HTML/JSON, go/no-go; flights by the
kinematic stand-in (tests/unit/hil/campaign/kinematic.py). Closed-loop: tests/integration/test_acceptance*.py."""

from __future__ import annotations

import hashlib
import json
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "campaign"))
from kinematic import kinematic_fly  # noqa: E402

from hil.acceptance import (  # noqa: E402
    AcceptanceProfileError,
    check_scenario,
    load_profile,
    run_acceptance,
    sha256_file,
)
from hil.cli import main  # noqa: E402
from hil.scenario import world_spec  # noqa: E402

REQUIRED = {"takeoff_hover_land", "goal_open", "forest_sparse", "forest_dense", "obstacle_3d", "narrow_passage",
            "moving_obstacle", "low_texture_walls", "stereo_dropouts", "offboard_loss"}


def test_shipped_profile_covers_the_issue() -> None:
    prof = load_profile()
    assert prof.name == "preflight" and {c.name for c in prof.checks} == REQUIRED
    by = {c.name: c for c in prof.checks}
    assert check_scenario(by["offboard_loss"]).pass_criteria.expect_failsafe
    drop = check_scenario(by["stereo_dropouts"])
    assert {(f.target, f.kind) for f in drop.faults} == {("left", "off"), ("both", "stuck")}
    sparse = check_scenario(by["forest_sparse"])
    assert sparse.world["generator"]["density_per_100m2"] == 5.0
    assert check_scenario(by["forest_dense"]).world["generator"]["density_per_100m2"] == 15.0
    assert world_spec(check_scenario(by["low_texture_walls"]).world).texture == "low"


def test_profile_errors_name_the_key(tmp_path: Path) -> None:
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump({"name": "x", "checks": [{"name": "a", "scenario": "hover", "treshold": {}}]}))
    with pytest.raises(AcceptanceProfileError, match=re.escape(f"{p}: checks.0.treshold: unknown key")):
        load_profile(p)
    p.write_text(yaml.safe_dump({"name": "x", "checks": [{"name": "a", "scenario": "no_such_scenario"}]}))
    with pytest.raises(AcceptanceProfileError, match="checks.a: unknown scenario 'no_such_scenario'"):
        load_profile(p)
    with pytest.raises(AcceptanceProfileError, match="unknown acceptance profile"):
        load_profile("nope")
    assert main(["acceptance", str(tmp_path / "missing.yaml"), "--quiet"]) == 2


def _small_profile(tmp_path: Path, goal_within_s: float = 60.0) -> Path:
    prof = {"name": "small", "checks": [
        {"name": "hover", "scenario": "hover", "thresholds": {"goal_within_s": 20}},
        {"name": "forest", "scenario": "forest_25x25", "seeds": [1, 2], "thresholds": {"goal_within_s": goal_within_s}},
        {"name": "offboard_loss", "scenario": "open_field", "overrides": {"faults": [{"at_s": 3.0, "target": "stack", "kind": "kill_stack"}]},
         "thresholds": {"expect_failsafe": True, "stack_no_crash": False}},
    ]}
    p = tmp_path / "small.yaml"
    p.write_text(yaml.safe_dump(prof))
    return p


def test_go_with_provenance(tmp_path: Path) -> None:
    weights = tmp_path / "w.pt"
    weights.write_bytes(b"weights-bytes")
    config = tmp_path / "stack.yaml"
    config.write_text("mono: {estimator: oracle}\n")
    res = run_acceptance(load_profile(_small_profile(tmp_path)), out_dir=tmp_path / "run", weights=weights,
                         config=config, workers=1, fly_fn=kinematic_fly)
    assert res.passed, res.checks
    s = json.loads((tmp_path / "run" / "acceptance.json").read_text())
    assert s["verdict"] == "GO" and s["harness_version"] == "0.1.0"
    assert s["weights_sha256"] == hashlib.sha256(b"weights-bytes").hexdigest() == sha256_file(weights)
    assert s["config_sha256"] == hashlib.sha256(config.read_bytes()).hexdigest()
    assert s["stack_version"]["version"]
    sc = json.loads((tmp_path / "run" / "flights" / "forest" / "seed1" / "scenario.json").read_text())
    assert sc["stack"]["config"] == str(config.resolve())
    assert sc["stack"]["extra_args"][-2:] == ["--weights", str(weights.resolve())]
    root = ET.parse(tmp_path / "run" / "junit.xml").getroot()
    suite = root.find("testsuite")
    assert suite is not None and suite.get("tests") == "4" and suite.get("failures") == "0"
    props = {p.get("name"): p.get("value") for p in suite.iter("property")}
    assert props["weights_sha256"] == s["weights_sha256"] and props["verdict"] == "GO"
    assert [c.get("name") for c in suite.iter("testcase")] == ["hover[seed=0]", "forest[seed=1]", "forest[seed=2]",
                                                               "offboard_loss[seed=0]"]
    page = (tmp_path / "run" / "report.html").read_text()
    assert ">GO<" in page and "flights/forest/seed1/index.html" in page
    assert (tmp_path / "run" / "flights" / "forest" / "seed1" / "trajectory.png").exists()


def test_no_go_when_a_threshold_fails(tmp_path: Path) -> None:
    res = run_acceptance(load_profile(_small_profile(tmp_path, goal_within_s=3.0)), out_dir=tmp_path / "run",
                         workers=1, fly_fn=kinematic_fly, write_flight_reports=False)
    assert not res.passed and res.summary["verdict"] == "NO-GO"
    by = {c["name"]: c for c in res.checks}
    assert not by["forest"]["passed"] and by["forest"]["failed_flights"] == 2
    assert by["hover"]["passed"] and by["offboard_loss"]["passed"]
    suite = ET.parse(tmp_path / "run" / "junit.xml").getroot().find("testsuite")
    assert suite is not None and suite.get("failures") == "2"
    fail = [c for c in suite.iter("testcase") if c.find("failure") is not None]
    assert "later than 3.0 s" in (fail[0].find("failure").get("message") or "")  # type: ignore[union-attr]
