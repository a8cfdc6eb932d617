from __future__ import annotations

import pytest

from hil.campaign.errors import FieldError
from hil.campaign.fields import FieldJitter, draw_field, jittered_world
from hil.scenario import load_scenario, world_spec
from vehicle.worlds import generate_world


def test_same_seed_same_field_independent_of_n() -> None:
    base = load_scenario("forest_25x25")
    a = [draw_field(base, 7, i) for i in range(3)]
    b = [draw_field(base, 7, i) for i in (2, 0, 1)]
    assert [f.world_digest for f in a] == [b[1].world_digest, b[2].world_digest, b[0].world_digest]
    assert [f.seed for f in a] == [b[1].seed, b[2].seed, b[0].seed]
    c = draw_field(base, 8, 0)
    assert c.world_digest != a[0].world_digest
    assert len({f.world_digest for f in a}) == 3


def test_jitter_applied_within_ranges() -> None:
    base = load_scenario("forest_25x25")
    jit = FieldJitter(density=(0.5, 0.6), size=(1.1, 1.2), spacing=(1.0, 1.0))
    f = draw_field(base, 1, 0, jit)
    assert 0.5 <= f.factors["density"] <= 0.6
    assert 1.1 <= f.factors["size"] <= 1.2
    assert f.factors["spacing"] == 1.0
    gen = world_spec(f.scenario.world).generator
    base_gen = world_spec(base.world).generator
    assert gen.density_per_100m2 == pytest.approx(base_gen.density_per_100m2 * f.factors["density"], rel=1e-5)
    assert gen.radius_max_m == pytest.approx(base_gen.radius_max_m * f.factors["size"], rel=1e-5)
    # the field really is the one the digest names, and it has the jittered density
    w = generate_world(world_spec(f.scenario.world), seed=f.seed)
    assert w.digest() == f.world_digest
    assert w.density_per_100m2("tree") == pytest.approx(gen.density_per_100m2, abs=0.05)


def test_generators_without_jitter_keys_vary_by_layout() -> None:
    base = load_scenario("narrow_passage")
    world = jittered_world(base.world, {"density": 2.0, "size": 2.0, "spacing": 2.0})
    assert world_spec(world).generator == world_spec(base.world).generator
    assert draw_field(base, 0, 0).world_digest != draw_field(base, 0, 1).world_digest


def test_bad_jitter_and_impossible_field_are_named() -> None:
    with pytest.raises(ValueError, match="jitter density"):
        FieldJitter(density=(1.2, 0.8))
    base = load_scenario("forest_25x25")
    # a clearance no forest of this density leaves: every redraw fails passability, quickly
    dense = base.model_copy(update={"world": {**base.world, "passable_clearance_m": 8.0, "max_attempts": 1}})
    with pytest.raises(FieldError, match="no valid field 0"):
        draw_field(dense, 0, 0, FieldJitter(density=(1.0, 1.0)))
