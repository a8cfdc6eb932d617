"""The CI campaign: closed-loop flights (hil.runner.fly, the real stack) on randomized fields,
with both baselines, on local worker processes and on a Dask LocalCluster; same seeds -> same
trajectories on either. The full campaign is a documented command (docs/campaigns.md)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hil.campaign import CampaignConfig, CampaignResult, run_campaign
from hil.scenario import load_scenario

pytestmark = [pytest.mark.slow, pytest.mark.integration]
FIELDS = 2
SEED = 11


@pytest.fixture(scope="module")
def local_campaign(tmp_path_factory: pytest.TempPathFactory) -> CampaignResult:
    base = load_scenario("forest_25x25")
    cfg = CampaignConfig(flights=FIELDS, seed=SEED, out_dir=tmp_path_factory.mktemp("local"), workers=2, n_worst=1)
    return run_campaign(base, cfg)


def test_campaign_flies_every_variant(local_campaign: CampaignResult) -> None:
    t = local_campaign.table["variants"]
    for v in ("avoidance", "no_avoidance", "oracle_depth"):
        errs = [o["error"] for o in local_campaign.outcomes if o["group"] == v and o.get("error")]
        assert not errs, f"{v}: harness errors (is the stack flag for this baseline there?): {errs[:1]}"
        assert t[v]["collision"]["n"] == FIELDS
        assert 0.0 <= t[v]["collision"]["ci_lo"] <= t[v]["collision"]["ci_hi"] <= 1.0
    for o in local_campaign.outcomes:
        assert o["sim_time_s"] > 3.0 and o["trajectory_digest"]
    data = json.loads((local_campaign.out_dir / "campaign.json").read_text())
    assert data["table"] == local_campaign.table
    assert (local_campaign.out_dir / "min_clearance.png").stat().st_size > 1000


def test_dask_cluster_gives_the_same_flights(local_campaign: CampaignResult, tmp_path: Path) -> None:
    from distributed import LocalCluster

    base = load_scenario("forest_25x25")
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        cfg = CampaignConfig(flights=FIELDS, seed=SEED, out_dir=tmp_path, scheduler=cluster.scheduler_address,
                             baselines=False, write_worst_reports=False)
        res = run_campaign(base, cfg)
    local = {o["key"]: o for o in local_campaign.outcomes if o["group"] == "avoidance"}
    for o in res.outcomes:
        assert o.get("error") is None, o.get("error")
        assert o["trajectory_digest"] == local[o["key"]]["trajectory_digest"], o["key"]
        assert o["world_digest"] == local[o["key"]]["world_digest"]
    assert res.table["variants"]["avoidance"] == local_campaign.table["variants"]["avoidance"] | {
        "worst": res.table["variants"]["avoidance"]["worst"]}
