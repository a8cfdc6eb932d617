"""Property: the default stack does not hit anything in passable randomized forests.

Hypothesis draws a passable 25 x 25 m forest of a given difficulty (density, trunk radius
scale, layout seed), flies it closed loop at the CI profile (160x120, lockstep, the shipped CNN depth) and
asserts no collision. On a failure hypothesis shrinks the field (smaller seed, lower density,
thinner trunks) and replays the minimal failing example last.

Regression hook: every failing example is remembered (``_FAILED``); the module fixture's
teardown writes the LAST one (hypothesis' final replay = the minimal field) to
``fixtures/regressions/<name>.yaml`` as an ordinary scenario. ``test_regression`` then flies
every YAML in fixtures/regressions/ as a parametrized test that must pass (no collision, the
scenario's pass criteria met): a field that once collided stays a test after the fix
(commit the YAML with the fix; delete it only when it is obsolete). Set
``HIL_NO_REGRESSION_WRITE=1`` to keep the tree clean while experimenting.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from hil.checks import judge
from hil.runner import FlightOptions, fly
from hil.scenario import REPO_ROOT, Scenario, load_scenario, scenario_from_dict, world_spec

REGRESSION_DIR = REPO_ROOT / "fixtures" / "regressions"
_FAILED: list[tuple[Scenario, str]] = []

pytestmark = [pytest.mark.slow, pytest.mark.property, pytest.mark.integration]


def field_scenario(seed: int, density: float, radius_scale: float) -> Scenario | None:
    """A forest_25x25 variant, or None when no passable field exists for it."""
    from vehicle.errors import WorldError
    from vehicle.worlds import generate_world

    base = load_scenario("forest_25x25")
    data = base.model_dump(mode="json")
    gen = world_spec(base.world).generator.model_dump()
    gen.update(density_per_100m2=density, radius_min_m=round(gen["radius_min_m"] * radius_scale, 4),
               radius_max_m=round(gen["radius_max_m"] * radius_scale, 4))
    data.update(name=f"regression_forest_d{density:g}_r{radius_scale:g}_s{seed}", seed=seed,
                world={**base.world, "generator": gen}, record_images=False,
                description=f"found by tests/property/test_fields_collision.py: density {density}, radius x{radius_scale}, seed {seed}")
    sc = scenario_from_dict(data, "property field")
    try:
        generate_world(world_spec(sc.world), seed=seed)
    except WorldError:
        return None
    return sc


def write_regression(sc: Scenario, why: str, directory: Path = REGRESSION_DIR) -> Path:
    """The scenario YAML of a failing field (name + digest of its content, so reruns overwrite)."""
    data = sc.model_dump(mode="json", exclude_defaults=True)
    data = {"name": sc.name, "description": f"{sc.description}. Failure: {why}", "seed": sc.seed,
            **{k: v for k, v in data.items() if k not in ("name", "description", "seed")}}
    text = yaml.safe_dump(data, sort_keys=False)
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"{sc.name}-{hashlib.sha256(text.encode()).hexdigest()[:8]}.yaml"
    path.write_text("# Minimal failing field written by the hypothesis hook in tests/property/test_fields_collision.py\n" + text)
    return path


@pytest.fixture(scope="module")
def regression_hook() -> Iterator[None]:
    _FAILED.clear()
    yield
    if _FAILED and not os.environ.get("HIL_NO_REGRESSION_WRITE"):
        sc, why = _FAILED[-1]
        write_regression(sc, why)


def fly_and_judge(sc: Scenario, out: Path) -> tuple[dict[str, Any], list[str]]:
    res = fly(sc, FlightOptions(out_dir=out, seed=sc.seed, record_images=False))
    return res.summary, judge(sc, res.record, res.summary)


_COUNTER = [0]


@settings(max_examples=3, deadline=None, derandomize=True, database=None,
          phases=[Phase.explicit, Phase.generate, Phase.shrink],
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(seed=st.integers(0, 1000), density=st.sampled_from([4.0, 6.0, 8.0]), radius_scale=st.sampled_from([0.8, 1.0]))
def test_no_collision_in_passable_fields(regression_hook: None, tmp_path_factory: pytest.TempPathFactory,
                                         seed: int, density: float, radius_scale: float) -> None:
    from hypothesis import assume

    sc = field_scenario(seed, density, radius_scale)
    assume(sc is not None)
    assert sc is not None
    _COUNTER[0] += 1
    summary, _failures = fly_and_judge(sc, tmp_path_factory.mktemp(f"field{_COUNTER[0]}"))
    assert summary.get("error") is None, f"harness error: {summary.get('error')}"
    if summary["collision"]:
        why = f"collision ({summary.get('collisions')} contacts) at seed {seed}"
        _FAILED.append((sc, why))
        pytest.fail(f"{sc.name}: {why}")


REGRESSIONS = sorted(REGRESSION_DIR.glob("*.yaml"))


@pytest.mark.parametrize("path", REGRESSIONS, ids=[p.stem for p in REGRESSIONS])
def test_regression(path: Path, tmp_path: Path) -> None:
    """Every field in fixtures/regressions/ flies as an ordinary test, with its pass criteria."""
    sc = load_scenario(path)
    summary, failures = fly_and_judge(sc, tmp_path / "flight")
    assert summary.get("error") is None, summary.get("error")
    assert not summary["collision"], f"{path.name}: {failures}"
    assert failures == [], f"{path.name}: {failures}"
