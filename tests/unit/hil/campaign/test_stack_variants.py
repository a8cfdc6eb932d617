"""``hil campaign --stack-variant``: another stack command on the same fields, compared field by field."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st
from kinematic import kinematic_fly

from hil.campaign import CampaignConfig, CampaignError, run_campaign
from hil.campaign.campaign import (
    build_jobs,
    draw_fields,
    paired_against,
    stack_variants,
    variant_scenario,
)
from hil.campaign.fields import FieldJitter
from hil.cli import main
from hil.runner import FlightOptions, FlightResult
from hil.scenario import Scenario, load_scenario

BLIND = ["python", "-m", "avoidance", "--blind"]  # a command the stand-in below flies straight at the goal


def fly_by_command(sc: Scenario, opt: FlightOptions) -> FlightResult:
    """The kinematic stand-in, flown straight (no avoidance) when the job's command is BLIND: the
    job's own command is what decides how it flies."""
    if opt.stack_command == BLIND:
        sc = sc.model_copy(update={"stack": sc.stack.model_copy(update={"kind": "straight"})})
    return kinematic_fly(sc, opt)


def test_stack_variants_parse_and_name_what_is_wrong() -> None:
    got = stack_variants(["cand=python -m avoidance --weights 'my w.pt'", "old.v2 = x"])
    assert got == {"stack_cand": ["python", "-m", "avoidance", "--weights", "my w.pt"], "stack_old.v2": ["x"]}
    for spec, msg in [("nocommand", "expected NAME=COMMAND"), ("=cmd", "expected NAME=COMMAND"),
                      ("a b=cmd", "expected NAME=COMMAND"), ("a=", "empty command"),
                      ("a=python 'unclosed", "does not parse")]:
        with pytest.raises(CampaignError, match=msg):
            stack_variants([spec])
    with pytest.raises(CampaignError, match="a second variant named stack_a"):
        stack_variants(["a=x", "a=y"])


def test_stack_variant_jobs_fly_the_same_fields_with_their_own_command(tmp_path: Path) -> None:
    base = load_scenario("forest_25x25")
    stacks = stack_variants([f"blind={' '.join(BLIND)}"])
    fields = draw_fields(base, 3, 4, FieldJitter())
    jobs = build_jobs(fields, ["avoidance", "stack_blind"], tmp_path, ["python", "-m", "avoidance"], None, None, stacks)
    by_group = {g: [j for j in jobs if j.group == g] for g in ("avoidance", "stack_blind")}
    assert [j.stack_command for j in by_group["stack_blind"]] == [BLIND] * 3
    assert [j.stack_command for j in by_group["avoidance"]] == [["python", "-m", "avoidance"]] * 3
    for a, b in zip(by_group["avoidance"], by_group["stack_blind"], strict=True):
        assert (a.index, a.seed, a.world_digest, a.scenario) == (b.index, b.seed, b.world_digest, b.scenario)
    assert variant_scenario(base, "stack_blind", None, stacks) == base


def test_campaign_compares_a_stack_variant_field_by_field(tmp_path: Path) -> None:
    res = run_campaign(load_scenario("forest_25x25"), CampaignConfig(
        flights=6, seed=2, out_dir=tmp_path, workers=1, baselines=False, write_worst_reports=False,
        stacks=stack_variants([f"blind={' '.join(BLIND)}"])), fly_fn=fly_by_command)
    assert list(res.table["variants"]) == ["avoidance", "stack_blind"]
    by = {(o["group"], o["index"]): o for o in res.outcomes}
    coll = {g: [i for i in range(6) if by[(g, i)]["collision"]] for g in ("avoidance", "stack_blind")}
    assert coll["avoidance"] == [] and coll["stack_blind"], coll  # the planned path is clear, the straight line is not
    d = res.table["paired"]["stack_blind"]
    assert d["fields"] == 6 and d["reference"] == "avoidance"
    assert d["collision"]["only_variant"] == coll["stack_blind"] and d["collision"]["only_reference"] == []
    assert d["collision"]["variant"] == len(coll["stack_blind"])
    assert d["collision"]["exact_p"] == pytest.approx(min(1.0, 2 * 0.5 ** len(coll["stack_blind"])), abs=1e-6)
    md = (tmp_path / "campaign.md").read_text()
    assert "## Field by field against avoidance" in md and "| stack_blind | 6 | 0 / " in md
    assert json.loads((tmp_path / "campaign.json").read_text())["table"]["paired"] == res.table["paired"]


def _outcomes(ref: list[bool], var: list[bool]) -> list[dict[str, object]]:
    out: list[dict[str, object]] = []
    for g, cs in (("avoidance", ref), ("stack_x", var)):
        out += [{"group": g, "index": i, "collision": c, "goal_reached": not c, "error": None} for i, c in enumerate(cs)]
    return out


def test_paired_counts_leave_out_fields_a_harness_error_lost() -> None:
    o = _outcomes([True, False, True, False], [False, True, True, True])
    o[3]["error"] = "stack would not start"  # avoidance field 3 did not fly: field 3 is not compared
    d = paired_against(o, "stack_x")
    assert d["fields"] == 3
    assert d["collision"]["only_reference"] == [0] and d["collision"]["only_variant"] == [1]
    assert d["collision"]["exact_p"] == 1.0 and d["collision"]["reference"] == 2 and d["collision"]["variant"] == 2


@given(st.lists(st.tuples(st.booleans(), st.booleans()), min_size=0, max_size=40))
def test_paired_comparison_is_symmetric(pairs: list[tuple[bool, bool]]) -> None:
    ref, var = [a for a, _ in pairs], [b for _, b in pairs]
    fwd = paired_against(_outcomes(ref, var), "stack_x")["collision"]
    swapped = _outcomes(var, ref)
    rev = paired_against(swapped, "stack_x")["collision"]
    assert fwd["only_reference"] == rev["only_variant"] and fwd["only_variant"] == rev["only_reference"]
    assert fwd["exact_p"] == rev["exact_p"] and 0.0 < fwd["exact_p"] <= 1.0
    k = len(fwd["only_reference"]) + len(fwd["only_variant"])
    assert fwd["variant"] - fwd["reference"] == len(fwd["only_variant"]) - len(fwd["only_reference"])
    if k and len(fwd["only_variant"]) in (0, k):  # all discordant fields one way: p = 2 / 2^k
        assert fwd["exact_p"] == pytest.approx(min(1.0, 2 * 0.5 ** k), abs=1e-6)


def test_cli_rejects_a_bad_stack_variant_before_flying(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["campaign", "forest_25x25", "--flights", "1", "--out", str(tmp_path / "c"), "--quiet",
               "--stack-variant", "no command here"])
    assert rc == 2
    assert "--stack-variant 'no command here': expected NAME=COMMAND" in capsys.readouterr().err
    assert not (tmp_path / "c").exists()
