import re

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hil.errors import ScenarioError
from hil.scenario import check_name, list_scenarios, load_scenario, scenario_from_dict, world_spec

REQUIRED = {
    "open_field", "forest_25x25", "forest_100x100", "forest_dense", "obstacle_3d",
    "narrow_passage", "moving_obstacle", "low_texture_walls",
}


def test_every_required_scenario_ships_and_validates():
    names = set(list_scenarios())
    assert names >= REQUIRED
    for n in names:
        sc = load_scenario(n)
        assert sc.name == n
        world_spec(sc.world)


def test_latency_defaults_to_one_frame_period():
    sc = load_scenario("forest_25x25")
    assert sc.latency_ns == sc.frame_period_ns == 100_000_000


def _write(tmp_path, text):
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    return p


def test_unknown_key_names_file_and_key(tmp_path):
    p = _write(tmp_path, "name: x\nworld: {preset: open}\nduraton_s: 3\n")
    with pytest.raises(ScenarioError) as e:
        load_scenario(p)
    assert str(p) in str(e.value) and "duraton_s" in str(e.value)


def test_wrong_type_names_nested_key(tmp_path):
    p = _write(tmp_path, "name: x\nworld: {preset: open}\nrig: {width: 161, height: 120}\n")
    with pytest.raises(ScenarioError, match=re.escape(f"{p}: rig: ")):
        load_scenario(p)


def test_world_errors_are_prefixed_with_world(tmp_path):
    p = _write(tmp_path, "name: x\nworld: {generator: {kind: forest, density_per_100m2: -1}}\n")
    with pytest.raises(ScenarioError, match=re.escape(f"{p}: world.generator.forest.density_per_100m2: ")):
        load_scenario(p)


def test_unknown_preset_lists_known(tmp_path):
    p = _write(tmp_path, "name: x\nworld: {preset: jungle}\n")
    with pytest.raises(ScenarioError, match=re.escape(f"{p}: world.preset: ") + ".*forest_25"):
        load_scenario(p)


def test_not_yaml_and_not_mapping(tmp_path):
    with pytest.raises(ScenarioError, match="not valid YAML"):
        load_scenario(_write(tmp_path, "name: [unclosed\n"))
    with pytest.raises(ScenarioError, match="mapping"):
        scenario_from_dict([1, 2])


def test_unknown_scenario_name_lists_known():
    with pytest.raises(ScenarioError, match="forest_25x25"):
        load_scenario("no_such_scenario")


def test_fault_timeline_validated():
    with pytest.raises(ScenarioError, match=re.escape("<dict>: faults.0.kind: ")):
        scenario_from_dict({"name": "x", "world": {"preset": "open"}, "faults": [{"at_s": 1, "kind": "melt"}]})


@given(st.text(max_size=12), st.sampled_from(["/\\ ", "/\\ []"]))
def test_check_name_accepts_exactly_the_names_without_the_forbidden_characters(name: str, forbidden: str) -> None:
    ok = bool(name) and not set(name) & set(forbidden)
    if ok:
        assert check_name(name, "thing", forbidden) == name
    else:
        with pytest.raises(ValueError, match="a thing name is non-empty"):
            check_name(name, "thing", forbidden)
