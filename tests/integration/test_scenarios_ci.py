"""Shipped scenarios flown end to end at the CI profile (160x120), judged by their own pass criteria."""

from __future__ import annotations

import pytest

from hil.checks import judge
from hil.scenario import load_scenario

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.hil_flight]


@pytest.mark.parametrize("name", ["hover", "open_field"])
def test_shipped_scenario_passes_its_criteria(hil_fly, name):
    res = hil_fly(name)
    failures = judge(load_scenario(name), res.record, res.summary)
    assert failures == [], failures
    assert res.summary["stack_exit_code"] == 0  # mission complete: landed at the goal
    assert res.summary["frames_answered"] > 0 and res.summary["frames_dropped"] == 0


@pytest.mark.parametrize("seed", [4, 10])
def test_default_stack_crosses_the_forest_with_the_cnn(hil_fly, seed):
    """The shipped stack (CNN depth, default config) through two fields of the paper's forest:
    no collision, goal reached. Lockstep makes each flight the same on every run."""
    res = hil_fly("forest_25x25", seed=seed, mono="cnn", record_images=False)
    assert res.summary["collision"] is False, judge(load_scenario("forest_25x25"), res.record, res.summary)
    assert res.summary["goal_reached"] is True, judge(load_scenario("forest_25x25"), res.record, res.summary)
    assert res.summary["stack_exit_code"] == 0
