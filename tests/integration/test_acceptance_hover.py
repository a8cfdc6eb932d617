"""``hil acceptance`` end to end on the real stack with a one-check profile (the full preflight
profile is a documented command): exit code, JUnit XML and the JSON provenance."""

from __future__ import annotations

import hashlib
import json
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml

import avoidance
import hil
from avoidance.config import DEFAULT_CONFIG_PATH
from avoidance.depthnet.checkpoint import default_weights_path
from hil.cli import main

pytestmark = [pytest.mark.slow, pytest.mark.integration]


def test_acceptance_cli_go(tmp_path: Path) -> None:
    prof = tmp_path / "tiny.yaml"
    prof.write_text(yaml.safe_dump({"name": "tiny", "checks": [
        {"name": "takeoff_hover_land", "scenario": "hover", "thresholds": {"goal_within_s": 20}}]}))
    config = DEFAULT_CONFIG_PATH
    weights = default_weights_path()
    args = ["acceptance", str(prof), "--out", str(tmp_path / "run"), "--quiet", "--workers", "1",
            "--config", str(config), "--weights", str(weights)]
    code = main(args)
    summary = json.loads((tmp_path / "run" / "acceptance.json").read_text())
    assert code == 0, summary["flights"]
    assert summary["verdict"] == "GO" and summary["harness_version"] == hil.__version__
    # the provenance names exactly the files that flew
    assert summary["config"] == str(config) and summary["weights"] == str(weights)
    assert summary["config_sha256"] == hashlib.sha256(config.read_bytes()).hexdigest()
    assert summary["weights_sha256"] == hashlib.sha256(weights.read_bytes()).hexdigest()
    assert summary["stack_version"]["version"] == avoidance.__version__
    assert "--version failed" not in summary["stack_version"]["source"]
    suite = ET.parse(tmp_path / "run" / "junit.xml").getroot().find("testsuite")
    assert suite is not None and suite.get("tests") == "1" and suite.get("failures") == "0"
    assert (tmp_path / "run" / "flights" / "takeoff_hover_land" / "seed0" / "index.html").exists()
