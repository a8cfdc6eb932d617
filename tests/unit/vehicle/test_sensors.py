from __future__ import annotations

import numpy as np
import pytest

from vehicle.errors import ConfigError
from vehicle.sensors import isa_pressure_pa
from vehicle.sim import SimConfig, Simulation
from vehicle.worlds import WorldSpec, generate_world


def test_rates_and_none_when_not_due(open_sim: Simulation) -> None:
    got = {"imu": 0, "gps": 0, "baro": 0}
    for _ in range(250):
        open_sim.step()
        for name in got:
            if getattr(open_sim, name).sample() is not None:
                got[name] += 1
    assert got == {"imu": 250, "gps": 10, "baro": 50}


def test_same_tick_same_sample(open_sim: Simulation) -> None:
    open_sim.step(25)
    a, b = open_sim.gps.sample(), open_sim.gps.sample()
    assert a is b and a is not None and a.time_ns == open_sim.time_ns


def test_imu_at_rest_reads_gravity_reaction(open_sim: Simulation) -> None:
    open_sim.step(100)
    acc = np.mean([s.accel_flu_mps2 for s in _samples(open_sim, 200)], axis=0)
    assert acc == pytest.approx([0.0, 0.0, 9.81], abs=0.25)


def _samples(sim: Simulation, n: int) -> list:
    out = []
    for _ in range(n):
        sim.step()
        s = sim.imu.sample()
        assert s is not None
        out.append(s)
    return out


def test_noise_statistics_and_baro(open_sim: Simulation) -> None:
    pos = []
    alts = []
    for _ in range(100):
        open_sim.step(25)
        g = open_sim.gps.sample()
        b = open_sim.baro.sample()
        assert g is not None and b is not None
        pos.append(g.position_enu_m)
        alts.append(b.altitude_m)
        assert b.pressure_pa == pytest.approx(isa_pressure_pa(b.altitude_m))
    std = np.std(np.asarray(pos), axis=0)
    assert std[0] == pytest.approx(0.1, rel=0.35) and std[2] == pytest.approx(0.15, rel=0.35)
    assert np.std(alts) == pytest.approx(0.1, rel=0.35)


def test_sensor_rate_must_fit_the_tick() -> None:
    with pytest.raises(ConfigError, match="position: rate_hz=7"):
        Simulation(SimConfig(position={"rate_hz": 7}), generate_world(WorldSpec(generator="open")))


def test_isa_sea_level() -> None:
    assert isa_pressure_pa(0.0) == 101325.0
    assert isa_pressure_pa(1000.0) == pytest.approx(89874.6, rel=1e-4)
