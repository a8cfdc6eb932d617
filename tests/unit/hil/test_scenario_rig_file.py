"""Scenarios with the rig and the vehicle from files; --rig/--vehicle; rig variants in a
campaign; an acceptance profile pinning one drone; ``hil import-calibration``."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest
import yaml

from avoidance.calibration import load_calibration
from avoidance.undistort import Undistorter
from hil.acceptance import AcceptanceProfileError, load_profile
from hil.acceptance.profile import check_scenario
from hil.campaign.campaign import build_jobs, draw_fields, rig_variants, variant_scenario
from hil.campaign.fields import FieldJitter
from hil.cli import main
from hil.errors import ScenarioError
from hil.scenario import load_scenario, scenario_from_dict, with_rig_vehicle
from vehicle.rig import RigConfig

ROOT = Path(__file__).resolve().parents[3]
KALIBR = ROOT / "fixtures" / "vehicle" / "calibrations" / "flight_fisheye_kalibr.yaml"
QUAD = ROOT / "fixtures" / "vehicle" / "quad_x_1200g.yaml"


def _scenario(tmp_path: Path, **extra: object) -> Path:
    p = tmp_path / "sc.yaml"
    p.write_text(yaml.safe_dump({"name": "mine", "world": {"preset": "forest_25"}, **extra}))
    return p


def test_default_scenario_rig_block_is_unchanged() -> None:
    """What the runner hands the simulation for a preset rig is exactly what it was."""
    sc = load_scenario("forest_25x25")
    assert sc.rig.sim_config() == {"preset": "sim", "resolution": "160x120"} and sc.quad == "quad_x_1200g"


def test_rig_and_vehicle_files_relative_to_the_scenario(tmp_path: Path) -> None:
    (tmp_path / "cal").mkdir()
    (tmp_path / "cal" / "rig.yaml").write_text(KALIBR.read_text())
    (tmp_path / "quad.yaml").write_text(QUAD.read_text().replace("mass_kg: 1.2 ", "mass_kg: 1.4 "))
    sc = load_scenario(_scenario(tmp_path, rig={"file": "cal/rig.yaml"}, vehicle={"file": "quad.yaml"}))
    assert sc.rig.file == str((tmp_path / "cal" / "rig.yaml").resolve())
    assert (sc.rig.width, sc.rig.height) == (160, 120)  # the file's own resolution, filled in
    assert sc.quad == str((tmp_path / "quad.yaml").resolve())
    again = scenario_from_dict(sc.model_dump(mode="json"))  # as a campaign worker reads it
    assert again.rig == sc.rig and again.quad == sc.quad
    cal = RigConfig.model_validate(sc.rig.sim_config()).build_calibration()
    assert cal.cameras["left"].distortion_model == "equidistant"
    big = load_scenario(_scenario(tmp_path, rig={"file": "cal/rig.yaml", "width": 320, "height": 240}))
    assert RigConfig.model_validate(big.rig.sim_config()).build_calibration().image_width == 320


@pytest.mark.parametrize(("block", "message"), [
    ({"rig": {"file": "missing.yaml"}}, r"rig.file: rig file .*missing.yaml: no such file"),
    ({"rig": {"file": "bad_rig.yaml"}}, r"rig.file: .*bad_rig.yaml: cam0.distortion_model"),
    ({"rig": {"preset": "flight", "file": "bad_rig.yaml"}}, r"rig: Value error, give either preset or file"),
    ({"rig": {"preset": "sim", "pitch_deg": 5}}, r"rig: Value error, mount_position_flu_m and pitch_deg place"),
    ({"rig": {"preset": "fisheye"}}, r"rig.preset: Input should be 'sim', 'flight' or 'forward'"),
    ({"vehicle": {"file": "bad_quad.yaml"}}, r"vehicle.file: .*bad_quad.yaml: mass_kg: Input should be greater"),
    ({"vehicle": {"file": "q.yaml", "preset": "quad_x_1200g"}}, r"vehicle: Value error, give exactly one"),
])
def test_errors_name_the_scenario_the_file_and_the_key(tmp_path: Path, block: dict, message: str) -> None:
    d = yaml.safe_load(KALIBR.read_text())
    d["cam0"]["distortion_model"] = "fov"
    (tmp_path / "bad_rig.yaml").write_text(yaml.safe_dump(d))
    (tmp_path / "bad_quad.yaml").write_text(QUAD.read_text().replace("mass_kg: 1.2 ", "mass_kg: -1 "))
    p = _scenario(tmp_path, **block)
    with pytest.raises(ScenarioError, match=re.escape(str(p)) + ": " + message):
        load_scenario(p)
    assert main(["check-scenario", str(p)]) == 2


def test_command_line_rig_and_vehicle(tmp_path: Path) -> None:
    sc = load_scenario("forest_25x25")
    f = with_rig_vehicle(sc, rig=str(KALIBR), vehicle=str(QUAD))
    assert f.rig.file == str(KALIBR) and f.quad == str(QUAD) and f.world == sc.world and f.seed == sc.seed
    fw = with_rig_vehicle(sc, rig="forward")
    assert fw.rig.preset == "forward" and fw.rig.file is None and (fw.rig.width, fw.rig.height) == (160, 120)
    with pytest.raises(ScenarioError, match="--rig fisheye: expected a rig preset"):
        with_rig_vehicle(sc, rig="fisheye")
    with pytest.raises(ScenarioError, match="rig file .*nope.yaml: no such file"):
        with_rig_vehicle(sc, rig=str(tmp_path / "nope.yaml"))
    assert main(["fly", "forest_25x25", "--rig", str(tmp_path / "nope.yaml"), "--quiet"]) == 2


def test_rig_variants_fly_the_same_fields_on_their_rigs(tmp_path: Path) -> None:
    base = load_scenario("forest_25x25")
    rigs = rig_variants(["forward", "flight", str(KALIBR)])
    assert list(rigs) == ["rig_forward", "rig_flight", "rig_flight_fisheye_kalibr"]
    fields = draw_fields(base, 3, 9, FieldJitter())
    variants = ["avoidance", *rigs]
    jobs = build_jobs(fields, variants, tmp_path, None, None, rigs)
    assert len(jobs) == 3 * len(variants)
    by_index: dict[int, set[str]] = {}
    for j in jobs:
        sc = scenario_from_dict(j.scenario)
        by_index.setdefault(j.index, set()).add(j.world_digest)
        want = {"avoidance": ("sim", None), "rig_forward": ("forward", None), "rig_flight": ("flight", None),
                "rig_flight_fisheye_kalibr": ("sim", str(KALIBR))}[j.group]
        assert (sc.rig.preset, sc.rig.file) == want, j.group
        assert sc.stack == base.stack and sc.world == fields[j.index].scenario.world
    assert all(len(v) == 1 for v in by_index.values())  # every variant flies field i
    with pytest.raises(Exception, match="a second variant named rig_flight"):
        rig_variants(["flight", "flight"])
    with pytest.raises(ScenarioError, match=re.escape(f"--rig-variant {tmp_path / 'x.yaml'}: rig file")):
        rig_variants([str(tmp_path / "x.yaml")])
    assert variant_scenario(base, "rig_forward", rigs).rig.preset == "forward"


def test_campaign_table_has_the_rig_variants_beside_the_others(tmp_path: Path) -> None:
    sys.path.insert(0, str(Path(__file__).resolve().parent / "campaign"))
    from kinematic import kinematic_fly

    from hil.campaign import CampaignConfig, run_campaign

    rigs = rig_variants(["forward", "flight"])
    res = run_campaign(load_scenario("forest_25x25"), CampaignConfig(
        flights=2, seed=5, out_dir=tmp_path, workers=1, baselines=False, rigs=rigs, write_worst_reports=False),
        fly_fn=kinematic_fly)
    assert list(res.table["variants"]) == ["avoidance", "rig_forward", "rig_flight"]
    assert all(v["flights"] == 2 for v in res.table["variants"].values())
    assert {o["group"] for o in res.outcomes} == {"avoidance", "rig_forward", "rig_flight"}
    flown = {o["group"]: scenario_from_dict(yaml.safe_load((tmp_path / "flights" / o["group"] / "0000" /
                                                            "scenario.json").read_text())).rig.preset
             for o in res.outcomes if o["index"] == 0}
    assert flown == {"avoidance": "sim", "rig_forward": "forward", "rig_flight": "flight"}
    assert "rig_forward" in (tmp_path / "campaign.md").read_text()


def test_acceptance_profile_pins_the_rig_and_vehicle(tmp_path: Path) -> None:
    (tmp_path / "my_rig.yaml").write_text(KALIBR.read_text())
    (tmp_path / "my_quad.yaml").write_text(QUAD.read_text())
    prof_file = tmp_path / "p.yaml"
    prof_file.write_text(yaml.safe_dump({"name": "mine", "rig": "my_rig.yaml", "vehicle": "my_quad.yaml", "checks": [
        {"name": "hover", "scenario": "hover"}, {"name": "forest", "scenario": "forest_25x25"}]}))
    prof = load_profile(prof_file)
    assert prof.rig == str((tmp_path / "my_rig.yaml").resolve())
    for c in prof.checks:
        sc = check_scenario(c, rig=prof.rig, vehicle=prof.vehicle)
        assert sc.rig.file == prof.rig and sc.quad == str((tmp_path / "my_quad.yaml").resolve())
    prof_file.write_text(yaml.safe_dump({"name": "mine", "rig": "gone.yaml", "checks": [
        {"name": "hover", "scenario": "hover"}]}))
    with pytest.raises(AcceptanceProfileError, match=re.escape(f"{prof_file}: rig: ") + ".*gone.yaml: no such file"):
        load_profile(prof_file)


def test_acceptance_run_records_the_pinned_drone(tmp_path: Path) -> None:
    import hashlib
    import json
    import xml.etree.ElementTree as ET

    sys.path.insert(0, str(Path(__file__).resolve().parent / "campaign"))
    from kinematic import kinematic_fly

    from hil.acceptance import run_acceptance

    (tmp_path / "my_rig.yaml").write_text(KALIBR.read_text())
    prof_file = tmp_path / "p.yaml"
    prof_file.write_text(yaml.safe_dump({"name": "mine", "rig": "my_rig.yaml", "checks": [
        {"name": "hover", "scenario": "hover", "thresholds": {"goal_within_s": 20}}]}))
    res = run_acceptance(load_profile(prof_file), out_dir=tmp_path / "run", workers=1, fly_fn=kinematic_fly,
                         write_flight_reports=False)
    s = json.loads((tmp_path / "run" / "acceptance.json").read_text())
    assert s["rig"] == str((tmp_path / "my_rig.yaml").resolve()) and s["vehicle"] is None
    assert s["rig_sha256"] == hashlib.sha256((tmp_path / "my_rig.yaml").read_bytes()).hexdigest()
    flown = json.loads((tmp_path / "run" / "flights" / "hover" / "seed0" / "scenario.json").read_text())
    assert flown["rig"]["file"] == s["rig"]
    suite = ET.parse(tmp_path / "run" / "junit.xml").getroot().find("testsuite")
    assert suite is not None
    props = {p.get("name"): p.get("value") for p in suite.iter("property")}
    assert props["rig_sha256"] == s["rig_sha256"]
    assert f"{s['rig']} sha256 {s['rig_sha256']}" in (tmp_path / "run" / "report.html").read_text()
    assert res.summary["rig"] == s["rig"]


def test_import_calibration_writes_what_the_stack_flies(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "rig.yaml"
    assert main(["import-calibration", str(KALIBR), "--out", str(out), "--width", "320", "--height", "240"]) == 0
    assert "equidistant 110.0 x" in capsys.readouterr().out
    cal = load_calibration(out)  # the stack's own reader
    assert cal.size == (320, 240) and cal.camera(0).distortion_model == "equidistant"
    und = Undistorter(cal)
    assert und.active and und.pinhole.camera(0).is_pinhole
    bad = tmp_path / "bad.yaml"
    bad.write_text("cam0: {camera_model: pinhole}\n")
    assert main(["import-calibration", str(bad), "--out", str(tmp_path / "x.yaml")]) == 2
    assert not (tmp_path / "x.yaml").exists()


if __name__ == "__main__":
    sys.exit(pytest.main([__file__]))
