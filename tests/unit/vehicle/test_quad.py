from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from vehicle.errors import ConfigError, SimulationError
from vehicle.quad import load_quad_params
from vehicle.sim import SimConfig, Simulation
from vehicle.worlds import WorldSpec, generate_world


def test_preset_matches_the_issue() -> None:
    q = load_quad_params()
    assert 1.0 <= q.mass_kg <= 1.5
    assert 0.2 <= q.arm_m <= 0.25
    assert q.thrust_to_weight == pytest.approx(2.0, rel=0.02)
    assert q.hover_command == pytest.approx(0.5, rel=0.02)
    # PX4 quad-X: 1 front-right CCW, 2 rear-left CCW, 3 front-left CW, 4 rear-right CW.
    pos = q.motor_positions_flu_m
    assert np.all(np.sign(pos[:, :2]) == [[1, -1], [-1, 1], [1, 1], [-1, -1]])
    assert list(q.spin_dirs) == [1, 1, -1, -1]
    assert np.allclose(np.linalg.norm(pos[:, :2], axis=1), q.arm_m)
    assert q.inertia.shape == (3, 3)


def test_unknown_key_is_named(tmp_path: Path) -> None:
    src = Path("fixtures/vehicle/quad_x_1200g.yaml").read_text() + "\nbogus_key: 1\n"
    f = tmp_path / "q.yaml"
    f.write_text(src)
    with pytest.raises(ConfigError, match=r"q\.yaml: bogus_key"):
        load_quad_params(f)


def test_cannot_hover_is_rejected(tmp_path: Path) -> None:
    src = Path("fixtures/vehicle/quad_x_1200g.yaml").read_text().replace("5.886", "2.0")
    f = tmp_path / "q.yaml"
    f.write_text(src)
    with pytest.raises(ConfigError, match="max_thrust_per_motor_n"):
        load_quad_params(f)


def _air_sim() -> Simulation:
    sim = Simulation(SimConfig(collision={"clearance_rate_hz": 0}), generate_world(WorldSpec(generator="open")), seed=0)
    sim.reset_pose([0.0, 0.0, 5.0], [0.0, 0.0, 0.0, 1.0])
    return sim


def test_hover_holds_and_torques_have_px4_signs() -> None:
    with _air_sim() as sim:
        h = sim.params.hover_command
        sim.quad.reset_actuators(h)
        sim.quad.set_motor_commands([h] * 4)
        sim.step(250)
        s = sim.true_state()
        assert abs(s.position_enu_m[2] - 5.0) < 0.02 and np.linalg.norm(s.angular_velocity_flu_radps) < 1e-6
        # More thrust on the CCW motors (1, 2) yaws the nose right: negative yaw rate about up.
        sim.quad.set_motor_commands([h + 0.05, h + 0.05, h - 0.05, h - 0.05])
        sim.step(25)
        w = sim.true_state().angular_velocity_flu_radps
        assert w[2] < -0.05 and abs(w[0]) < 1e-6 and abs(w[1]) < 1e-6
    with _air_sim() as sim:
        h = sim.params.hover_command
        sim.quad.reset_actuators(h)
        # More thrust on the left motors (2 rear-left, 3 front-left) rolls right-wing-down: +x rotation in FLU.
        sim.quad.set_motor_commands([h - 0.02, h + 0.02, h + 0.02, h - 0.02])
        sim.step(25)
        w = sim.true_state().angular_velocity_flu_radps
        assert w[0] > 0.1 and abs(w[1]) < 1e-6


def test_motor_lag_is_first_order() -> None:
    with _air_sim() as sim:
        q = sim.params
        sim.quad.set_motor_commands([1.0] * 4)
        n = round(q.tau_motor_s * sim.config.physics_rate_hz)
        sim.step(n)
        frac = sim.quad.motor_thrusts_n / q.max_thrust_per_motor_n
        expected = 1 - math.exp(-n / sim.config.physics_rate_hz / q.tau_motor_s)
        assert np.allclose(frac, expected, rtol=1e-9)


def test_bad_commands_are_rejected_and_saturated() -> None:
    with _air_sim() as sim:
        with pytest.raises(SimulationError, match="shape"):
            sim.quad.set_motor_commands([0.5, 0.5])
        with pytest.raises(SimulationError, match="non-finite"):
            sim.quad.set_motor_commands([0.5, math.nan, 0.5, 0.5])
        sim.quad.set_motor_commands([2.0, -1.0, 0.5, 0.5])
        assert list(sim.quad.motor_commands) == [1.0, 0.0, 0.5, 0.5]


def test_full_thrust_climbs_at_about_one_g() -> None:
    with _air_sim() as sim:
        sim.quad.reset_actuators(1.0)
        sim.step(50)
        s0 = sim.true_state()
        sim.step(50)
        s1 = sim.true_state()
        acc = (s1.velocity_enu_mps[2] - s0.velocity_enu_mps[2]) / 0.2
        assert 8.0 < acc < 9.9  # (TW 2 - 1) g minus vertical drag


def test_drag_limits_speed() -> None:
    with _air_sim() as sim:
        sim.reset_pose([0.0, 0.0, 5.0], velocity_enu_mps=[5.0, 0.0, 0.0])
        sim.quad.reset_actuators(sim.params.hover_command)
        sim.step(25)
        assert sim.true_state().velocity_enu_mps[0] < 5.0 - 0.5 * 0.25 * 5.0 / 1.2 * 0.1
