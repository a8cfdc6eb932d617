"""A real vehicle world and a synthetic avoidance flight record through it."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from hil.record import FlightRecord, FlightRecorder
from vehicle.worlds import World, generate_world


def forest(seed: int = 1) -> World:
    """The paper's 25 m x 25 m forest from the vehicle package (start (-10.5, 0), goal (10.5, 0))."""
    return generate_world("forest_25", seed=seed)


def synthetic_flight(out: Path, *, collide: bool = True, x0: float = -12.5) -> FlightRecord:
    """20 s weaving from (x0, 0) to the goal at (x0 + 25, 0), 2 m up; stack values every frame."""
    rec = FlightRecorder(out, images=False)
    for k in range(1001):
        t_ns = k * 20_000_000
        t = t_ns / 1e9
        x = x0 + 25.0 * t / 20.0
        y = 2.0 * math.sin(t / 2.0)
        vx, vy = 1.25, math.cos(t / 2.0)
        yaw = math.atan2(vy, vx)
        rec.add_state(t_ns, truth_position_enu=[x, y, 2.0], truth_velocity_enu=[vx, vy, 0.0],
                      truth_quat_xyzw=[0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)],
                      est_position_ned=[y + 0.1, x - 0.05, -2.02], est_velocity_ned=[vy, vx, 0.0],
                      est_yaw_ned_rad=math.pi / 2 - yaw, min_clearance_m=1.0 + math.cos(t))
        if k % 5 == 0:
            p = 0.5 + 0.5 * math.sin(t)
            rec.add_images(t_ns, k // 5, left_rgb=np.zeros((2, 2, 3), np.uint8),
                           right_rgb=None if k % 50 == 0 else np.zeros((2, 2, 3), np.uint8))
            rec.add_stack_value(t_ns, "p_coll", p)
            rec.add_stack_value(t_ns, "v_d", 2.0 * (1 - p) + 0.3)
            rec.add_stack_value(t_ns, "psi_t", math.pi / 2 - yaw)
            rec.add_stack_value(t_ns, "lat_ms", float(10 + (k // 5) % 10))
        if k == 100:
            rec.add_event(t_ns, "mode", "OFFBOARD")
        if collide and k == 600:
            rec.add_collision(t_ns, [x, y, 2.0], "tree_7")
    return rec.close({"scenario": "forest25", "seed": 3, "goal_enu": [x0 + 25.0, 0.0, 2.0],
                      "goal_radius_m": 1.0, "wall_time_s": 5.0, "start_enu": [x0, 0.0, 0.0]})
