from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import pytest

from hil.autopilot import Autopilot, AutopilotConfig, LinkConfig
from hil.autopilot.testing import LockstepClient
from vehicle.sim import SimConfig, Simulation
from vehicle.worlds import generate_world

Factory = Callable[..., tuple[Autopilot, LockstepClient]]


@pytest.fixture
def make_ap() -> Iterator[Factory]:
    made: list[tuple[Any, Autopilot, LockstepClient]] = []

    def factory(seed: int = 0, key: bytes | None = None, client_key: bytes | None = None, **cfg: Any) -> tuple[Autopilot, LockstepClient]:
        sim = Simulation(SimConfig(), generate_world("open"), seed=seed)
        links = [LinkConfig(name="offboard", local_port=0, remote_port=9)]
        config = AutopilotConfig(links=links, signing_key_hex=key.hex() if key else None, **cfg)
        ap = Autopilot(sim, config, seed=seed)
        client = LockstepClient(ap, signing_key=client_key)
        made.append((sim, ap, client))
        return ap, client

    yield factory
    for sim, ap, client in made:
        client.close()
        ap.close()
        sim.close()
