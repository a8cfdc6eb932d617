from __future__ import annotations

import numpy as np
import pytest

from vehicle.errors import ConfigError
from vehicle.sim import SimConfig, Simulation, check_physics_rate, trajectory_digest
from vehicle.worlds import Obstacle, World, WorldSpec, generate_world


def single_obstacle_world(*obstacles: Obstacle) -> World:
    return World.custom(obstacles, start_xy_m=(-10.0, 0.0), goal_xy_m=(10.0, 0.0))


@pytest.mark.parametrize("rate", [240, 300, 333, 100])
def test_rates_that_do_not_divide_or_are_slow_are_rejected(rate: int) -> None:
    with pytest.raises(ConfigError, match=f"physics_rate_hz={rate}"):
        check_physics_rate(rate)
    with pytest.raises(ConfigError, match="physics_rate_hz"):
        from vehicle.config import validate_model

        validate_model(SimConfig, {"physics_rate_hz": rate}, "sim.yaml")


def test_unknown_config_key_rejected() -> None:
    from vehicle.config import validate_model

    with pytest.raises(ConfigError, match="sim.yaml: rig.bogus"):
        validate_model(SimConfig, {"rig": {"bogus": 1}}, "sim.yaml")


def test_integer_clock(open_sim: Simulation) -> None:
    assert open_sim.physics_dt_ns == 4_000_000 and open_sim.time_ns == 0
    open_sim.step(3)
    assert open_sim.time_ns == 12_000_000 and isinstance(open_sim.time_ns, int)


def _fly(seed: int, world_seed: int = 3, ticks: int = 300) -> tuple[str, str]:
    world = generate_world("forest_25", seed=world_seed)
    states = []
    with Simulation(SimConfig(), world, seed=seed) as sim:
        rng = np.random.default_rng(99)
        h = sim.params.hover_command
        for k in range(ticks):
            if k % 10 == 0:
                sim.quad.set_motor_commands(h * 1.2 + rng.uniform(-0.05, 0.05, 4))
            sim.step()
            states.append(sim.true_state())
            sim.imu.sample()
        imu = sim.imu.sample()
        assert imu is not None
        return trajectory_digest(states), imu.accel_flu_mps2.tobytes().hex()


def test_same_seed_same_trajectory_digest() -> None:
    a, ia = _fly(seed=5)
    b, ib = _fly(seed=5)
    assert a == b and ia == ib
    _, ic = _fly(seed=6, ticks=50)
    assert ic != _fly(seed=5, ticks=50)[1]  # sensor noise follows the seed


def test_several_simulations_in_one_process_are_independent() -> None:
    w = generate_world(WorldSpec(generator="open"))
    with Simulation(SimConfig(), w) as a, Simulation(SimConfig(), w) as b:
        assert a.client_id != b.client_id
        a.reset_pose([0, 0, 5])
        a.step(100)  # free fall in a only
        b.step(100)
        assert a.true_state().position_enu_m[2] == pytest.approx(5.0 - 0.5 * 9.81 * 0.4**2, abs=0.03)
        assert abs(b.true_state().position_enu_m[2] - 0.041) < 0.01


def test_start_faces_the_goal_on_the_ground(open_sim: Simulation) -> None:
    s = open_sim.true_state()
    assert np.allclose(s.position_enu_m[:2], open_sim.world.start_enu_m[:2])
    assert s.position_enu_m[2] < 0.1


def test_obstacle_contact_is_a_collision() -> None:
    tree = Obstacle("cylinder", (0.0, 0.0, 3.0), (0.4, 0.4, 6.0), "tree")
    with Simulation(SimConfig(), single_obstacle_world(tree)) as sim:
        sim.reset_pose([-1.0, 0.0, 1.5], velocity_enu_mps=[3.0, 0.0, 0.0])
        sim.quad.reset_actuators(sim.params.hover_command)
        hits = []
        for _ in range(60):
            sim.step()
            hits += sim.collisions()
        assert hits and hits[0].kind == "obstacle" and hits[0].role == "tree" and hits[0].obstacle_index == 0
        assert sim.collisions(since_ns=0) == hits


def test_prop_discs_collide_not_only_the_hub() -> None:
    # A post that passes beside the hub but through the front-left prop disc.
    post = Obstacle("cylinder", (0.24, 0.16, 2.0), (0.04, 0.04, 4.0), "post")
    with Simulation(SimConfig(), single_obstacle_world(post)) as sim:
        sim.reset_pose([0.0, 0.0, 1.5])
        sim.step()
        assert any(c.kind == "obstacle" for c in sim.collisions())


def test_gentle_landing_is_not_a_collision_but_a_crash_is(open_sim: Simulation) -> None:
    open_sim.step(50)
    assert open_sim.collisions() == []
    open_sim.reset_pose([0.0, 0.0, 0.1], velocity_enu_mps=[0.0, 0.0, -0.4])
    h = open_sim.params.hover_command
    open_sim.quad.reset_actuators(0.9 * h)  # descending at ~0.5 m/s, like a landing
    open_sim.step(60)
    open_sim.quad.reset_actuators(0.0)
    assert open_sim.collision_count == 0
    open_sim.reset_pose([0.0, 0.0, 0.3], velocity_enu_mps=[0.0, 0.0, -4.0])
    open_sim.step(30)
    hits = open_sim.collisions()
    assert hits and hits[0].kind == "ground" and hits[0].speed_mps > 1.0


def test_clearance_is_exact_near_a_cylinder() -> None:
    tree = Obstacle("cylinder", (0.0, 0.0, 3.0), (0.4, 0.4, 6.0), "tree")
    with Simulation(SimConfig(), single_obstacle_world(tree)) as sim:
        q = sim.params
        # Nose toward the tree (yaw 0, east): the front prop discs are nearest.
        sim.reset_pose([-2.0, 0.0, 1.5])
        # Nearest point of the vehicle: front prop disc edges at x = arm/sqrt2 + ... along the line to the tree.
        d_centre = 2.0 - 0.2
        c = sim.min_clearance_m()
        m = q.motor_positions_flu_m[0]
        # Closest point of a disc centred at m (radius R) to the tree axis (0, 0): distance from tree axis.
        expected = np.hypot(2.0 - m[0], m[1]) - q.prop_radius_m - 0.2
        assert c == pytest.approx(expected, abs=0.01)
        assert c < d_centre
        # Far away: the analytic lower bound, at least the cap.
        sim.reset_pose([-9.0, 0.0, 1.5])
        assert sim.min_clearance_m() >= sim.config.collision.clearance_cap_m


def test_moving_obstacle_moves_and_is_tracked() -> None:
    world = generate_world(WorldSpec(generator={"kind": "moving", "n_people": 1, "background_density_per_100m2": 0}))
    (i,) = world.moving_obstacles
    person = world.obstacles[i]
    with Simulation(SimConfig(), world) as sim:
        sim.step(250)
        expected = person.position_at(sim.time_ns)
        import pybullet as p

        pos, _ = p.getBasePositionAndOrientation(sim.scene.obstacle_ids[i], physicsClientId=sim.client_id)
        assert np.allclose(pos, expected)
        assert not np.allclose(expected, person.position_at(0))
        sim.reset_pose([expected[0] - 1.0, expected[1], 1.0])
        assert sim.min_clearance_m() < 1.0
