"""Campaign mechanics on the real world generator, with the kinematic stand-in flight
(kinematic.py) instead of closed-loop flights (those are in tests/integration/test_campaign*.py)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from kinematic import kinematic_fly

from hil.campaign import CampaignConfig, CampaignError, run_campaign, variant_scenario
from hil.campaign.campaign import ORACLE_PERFECT_FLAG
from hil.scenario import load_scenario


def test_variants_change_only_the_stack() -> None:
    base = load_scenario("forest_25x25")
    s = variant_scenario(base, "no_avoidance")
    o = variant_scenario(base, "oracle_depth")
    assert s.stack.kind == "straight" and s.world == base.world and s.seed == base.seed
    assert o.stack.mono == "oracle" and ORACLE_PERFECT_FLAG in o.stack.extra_args
    assert variant_scenario(o, "oracle_depth").stack.extra_args.count(ORACLE_PERFECT_FLAG) == 1
    with pytest.raises(CampaignError, match="unknown campaign variant"):
        variant_scenario(base, "nope")


@pytest.fixture(scope="module")
def campaign_pair(tmp_path_factory: pytest.TempPathFactory) -> tuple[object, object]:
    base = load_scenario("forest_25x25")
    out = tmp_path_factory.mktemp("camp")
    a = run_campaign(base, CampaignConfig(flights=4, seed=3, out_dir=out / "a", workers=1, n_worst=1),
                     fly_fn=kinematic_fly)
    b = run_campaign(base, CampaignConfig(flights=4, seed=3, out_dir=out / "b", workers=1, n_worst=1,
                                          write_worst_reports=False), fly_fn=kinematic_fly)
    return a, b


def test_same_seeds_same_table(campaign_pair: tuple[object, object]) -> None:
    a, b = campaign_pair
    assert a.table == b.table  # type: ignore[attr-defined]
    assert a.table["variants"]["avoidance"]["trajectories_digest"] == b.table["variants"]["avoidance"]["trajectories_digest"]  # type: ignore[attr-defined]


def test_rates_and_baselines_on_the_same_fields(campaign_pair: tuple[object, object]) -> None:
    a = campaign_pair[0]
    t = a.table  # type: ignore[attr-defined]
    assert set(t["variants"]) == {"avoidance", "no_avoidance", "oracle_depth"}
    by = {}
    for o in a.outcomes:  # type: ignore[attr-defined]
        by.setdefault(o["index"], set()).add((o["seed"], o["world_digest"]))
    assert all(len(v) == 1 for v in by.values()), "every variant must fly the same field i"
    av, st = t["variants"]["avoidance"], t["variants"]["no_avoidance"]
    assert av["collision"]["k"] == 0 and av["goal"]["k"] == 4
    assert st["collision"]["k"] >= 2  # the straight line through a 25 x 25 m forest mostly hits a tree
    assert st["success"]["k"] == 4 - st["collision"]["k"]
    assert 0.0 < av["collision"]["ci_hi"] < 0.6
    assert av["time_to_goal_s"]["n"] == 4 and av["time_to_goal_s"]["median"] > 5.0
    assert av["min_clearance_m"]["min"] >= 0.25


def test_outputs_and_worst_flight_reports(campaign_pair: tuple[object, object]) -> None:
    a = campaign_pair[0]
    out: Path = a.out_dir  # type: ignore[attr-defined]
    for name in ("campaign.md", "campaign.json", "time_to_goal.png", "min_clearance.png", "outcomes.jsonl"):
        assert (out / name).stat().st_size > 0, name
    data = json.loads((out / "campaign.json").read_text())
    assert data["table"] == a.table  # type: ignore[attr-defined]
    worst = data["table"]["variants"]["no_avoidance"]["worst"][0]
    assert worst["collision"] is True and worst["failures"]
    link = data["worst_reports"][worst["folder"]]
    assert (out / link).exists() and (out / worst["folder"] / "trajectory.png").exists()
    md = (out / "campaign.md").read_text()
    assert "| avoidance | 4 | 0 | 0.0 % [0.0, " in md and f"]({link})" in md


def test_the_summary_says_which_machine_flew_it(campaign_pair: tuple[object, object]) -> None:
    a = campaign_pair[0]
    m = a.timing["machine"]  # type: ignore[attr-defined]
    assert m["cpu"] and m["cores"] >= 1 and m["python"].startswith("3.")
    assert m["packages"]["numpy"] and m["packages"]["pybullet"] and "onnxruntime" in m["packages"]
    assert "machine" not in a.table  # type: ignore[attr-defined]  # the table stays a function of the flights
    md = (a.out_dir / "campaign.md").read_text()  # type: ignore[attr-defined]
    assert f" on {m['cpu']} ({m['cores']} cores" in md


def test_collisions_are_described_by_how_they_happened(campaign_pair: tuple[object, object]) -> None:
    a = campaign_pair[0]
    t = a.table  # type: ignore[attr-defined]
    st, av = t["variants"]["no_avoidance"]["contacts"], t["variants"]["avoidance"]["contacts"]
    assert av == {"collisions": 0, "described": 0, "front": 0, "side": 0, "rear": 0, "flew_into": 0, "flights": []}
    assert st["collisions"] == t["variants"]["no_avoidance"]["collision"]["k"] == st["described"]
    # the straight line flies east, nose east, at 2 m/s: what it hits is ahead or beside, never behind
    assert st["rear"] == 0 and st["front"] + st["side"] == st["collisions"]
    for g in st["flights"]:
        assert g["other"] == "tree" and g["speed_mps"] == pytest.approx(2.0)
        assert g["bearing_nose_deg"] == g["bearing_velocity_deg"]
    hit = {o["index"] for o in a.outcomes if o["group"] == "no_avoidance" and o["collision"]}  # type: ignore[attr-defined]
    assert [g["index"] for g in st["flights"]] == sorted(hit)
    md = (a.out_dir / "campaign.md").read_text()  # type: ignore[attr-defined]
    assert "## How the collisions happened" in md
    assert f"| no_avoidance | {st['collisions']} | {st['front']} | {st['side']} | 0 | {st['flew_into']} |" in md


def test_local_workers_give_the_same_table(campaign_pair: tuple[object, object], tmp_path: Path) -> None:
    base = load_scenario("forest_25x25")
    c = run_campaign(base, CampaignConfig(flights=4, seed=3, out_dir=tmp_path, workers=2, n_worst=1,
                                          write_worst_reports=False),
                     fly_fn=kinematic_fly)
    assert c.table == campaign_pair[0].table  # type: ignore[attr-defined]


def test_bad_arguments() -> None:
    base = load_scenario("forest_25x25")
    with pytest.raises(CampaignError, match="--flights"):
        run_campaign(base, CampaignConfig(flights=0), fly_fn=kinematic_fly)
