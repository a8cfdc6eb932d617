from __future__ import annotations

from collections.abc import Iterator

import pytest

from vehicle.sim import SimConfig, Simulation
from vehicle.worlds import WorldSpec, generate_world


@pytest.fixture
def open_sim() -> Iterator[Simulation]:
    world = generate_world(WorldSpec(generator="open"))
    with Simulation(SimConfig(), world, seed=0) as sim:
        yield sim
