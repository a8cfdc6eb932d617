"""World generator properties: same seed -> same world; density honoured; passable honoured; start/goal free."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vehicle.errors import WorldError
from vehicle.geometry import signed_distance
from vehicle.worlds import WorldSpec, generate_world

pytestmark = pytest.mark.property
SETTINGS = settings(max_examples=15, deadline=None)

seeds = st.integers(0, 2**31 - 1)
kinds = st.sampled_from(["forest", "boxes", "walls", "obstacles3d", "moving"])


@given(seed=seeds, kind=kinds)
@SETTINGS
def test_same_seed_same_world(seed: int, kind: str) -> None:
    spec = WorldSpec(generator=kind, size_m=(20.0, 20.0))
    a, b = generate_world(spec, seed=seed), generate_world(spec, seed=seed)
    assert a == b and a.digest() == b.digest()


@given(seed=seeds, density=st.floats(0.5, 10.0), clearance=st.floats(0.3, 0.8))
@SETTINGS
def test_forest_density_and_passability(seed: int, density: float, clearance: float) -> None:
    spec = WorldSpec(generator={"kind": "forest", "density_per_100m2": density, "min_spacing_m": 1.0},
                     size_m=(20.0, 20.0), passable_clearance_m=clearance)
    try:
        w = generate_world(spec, seed=seed)
    except WorldError:
        return  # an explicit refusal is allowed; a silent violation is not
    assert w.density_per_100m2("tree") == pytest.approx(density, abs=100.0 / 400.0 / 2 + 1e-9)
    # Independent check: the planner's path keeps the clearance (analytic distances, not the grid).
    path = w.free_path(clearance)
    assert path is not None
    pts = np.column_stack([path, np.full(len(path), w.flight_altitude_m)])
    assert signed_distance(w.obstacles, pts).min() >= clearance - 1e-6


@given(seed=seeds, kind=kinds)
@SETTINGS
def test_start_and_goal_free(seed: int, kind: str) -> None:
    spec = WorldSpec(generator=kind, size_m=(20.0, 20.0))
    w = generate_world(spec, seed=seed)
    keep = spec.keepout_radius_m
    for t_ns in (0, 3_000_000_000, 7_500_000_000):
        for pt in (w.start_enu_m, w.goal_enu_m):
            for z in (0.2, w.flight_altitude_m, 3.0):
                d = signed_distance(w.obstacles, [[pt[0], pt[1], z]], t_ns)[0]
                assert d >= keep - 1e-9
