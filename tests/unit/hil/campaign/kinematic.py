"""A kinematic stand-in flight for unit tests of campaigns and matrices (not the product).

The product always flies through hil.runner.fly; these tests need hundreds of flights in
seconds, so this function "flies" the real generated world kinematically: ``stack.kind ==
straight`` flies the straight line (and hits what is on it), otherwise it follows
vehicle.geometry.plan_path with the world's passability clearance. Fault timelines act as a
well-behaved stack would: both cameras lost -> zero velocity command and hover, ``scale_s``
held while a camera is bad; kill/hang -> stack gone, failsafe event after COM_OF_LOSS_T, land.
It records through the real FlightRecorder, so load_record and the flight report work on it.
"""

from __future__ import annotations

import hashlib
from typing import Any

import numpy as np

from hil.record import FlightRecorder
from hil.runner import FlightOptions, FlightResult
from hil.scenario import Scenario, world_spec
from vehicle.geometry import plan_path
from vehicle.worlds import generate_world

DT_NS = 100_000_000
SPEED = 2.0
VEHICLE_RADIUS_M = 0.25


def _nearest(world: Any, p: np.ndarray, t_ns: int) -> tuple[float, np.ndarray]:
    """Clearance to the nearest obstacle and the point of its footprint nearest to ``p``."""
    best, point = np.inf, p.copy()
    for o in world.obstacles:
        c = o.position_at(t_ns)
        d = float(np.hypot(*(p[:2] - c[:2])))
        if d - o.footprint_radius_m < best:
            best = d - o.footprint_radius_m
            u = (p[:2] - c[:2]) / d if d > 0 else np.zeros(2)
            point = np.array([*(c[:2] + u * o.footprint_radius_m), p[2]])
    return float(best), point


def _clearance(world: Any, p: np.ndarray, t_ns: int) -> float:
    return _nearest(world, p, t_ns)[0]


def kinematic_fly(sc: Scenario, opt: FlightOptions) -> FlightResult:
    seed = sc.seed if opt.seed is None else opt.seed
    world = generate_world(world_spec(sc.world), seed=seed)
    start = np.array(world.start_enu_m[:2])
    goal = np.array(world.goal_enu_m[:2])
    if sc.stack.kind == "straight":
        path = np.array([start, goal])
    else:
        spec = world.spec
        path = plan_path(world.obstacles, world.bounds_min_enu_m, world.bounds_max_enu_m, start, goal,
                         spec.flight_altitude_m, spec.passable_clearance_m or 0.6, spec.passability_resolution_m)
        assert path is not None
    if len(path) < 2:  # start == goal (hover)
        path = np.array([start, start])
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    rng = np.random.default_rng(seed)
    opt.out_dir.mkdir(parents=True, exist_ok=True)
    (opt.out_dir / "stack.log").write_text("kinematic stand-in\n")
    rec = FlightRecorder(opt.out_dir, images=False)
    faults = list(sc.faults)
    events: list[tuple[int, str, str]] = []
    s_along, scale = 0.0, 1.0
    t = 0
    collided = False
    goal_t: int | None = None
    stack_gone: int | None = None
    z = sc.flight_altitude_m
    digest = hashlib.sha256()
    end_ns = round(sc.duration_s * 1e9)
    while t < end_ns:
        active = [f for f in faults if f.at_s * 1e9 <= t and (f.duration_s is None or t < (f.at_s + f.duration_s) * 1e9)]
        lost_both = any(f.target == "both" and f.kind in ("off", "stuck", "garbage") for f in active)
        cam_bad = any(f.target in ("left", "right", "both") for f in active)
        proc = [f for f in active if f.target == "stack"]
        if proc and stack_gone is None:
            stack_gone = t
            rec.add_event(t, "stack_exit", "stack is gone (exit code -9)")
        if stack_gone is not None:
            if t - stack_gone == 1_000_000_000:
                rec.add_event(t, "autopilot", "Failsafe: offboard lost, landing")
            if t - stack_gone >= 1_000_000_000:
                z = max(0.0, z - 0.5 * DT_NS / 1e9)
            v = 0.0
        else:
            v = 0.0 if (lost_both or goal_t is not None) else SPEED
            rec.add_command(t, t, vx=v, vy=0.0, vz=0.0, yaw_rad=0.0, yaw_rate_radps=0.0, type_mask=0, frame=1)
            if not cam_bad:
                scale += float(rng.normal(0, 0.01))
            rec.add_stack_value(t, "scale_s", scale)
        s_along = min(s_along + v * DT_NS / 1e9, float(cum[-1]))
        k = int(np.clip(np.searchsorted(cum, s_along, side="right") - 1, 0, len(seg) - 1))
        f = (s_along - cum[k]) / seg[k] if seg[k] > 0 else 0.0
        p2 = path[k] + f * (path[k + 1] - path[k])
        pos = np.array([p2[0], p2[1], z])
        clear = _clearance(world, pos, t)
        digest.update(pos.tobytes())
        rec.add_state(t, truth_position_enu=pos, truth_velocity_enu=[v, 0, 0], truth_quat_xyzw=[0, 0, 0, 1],
                      est_position_ned=[pos[1], pos[0], -pos[2]], est_velocity_ned=[0, v, 0], est_yaw_ned_rad=0.0,
                      min_clearance_m=clear)
        if clear < VEHICLE_RADIUS_M:
            collided = True
            rec.add_collision(t, _nearest(world, pos, t)[1], "tree")
            break
        if goal_t is None and np.linalg.norm(p2 - goal) <= sc.goal_radius_m:
            goal_t = t
            rec.add_event(t, "goal", "goal")
            end_ns = min(end_ns, t + 1_000_000_000)
        if stack_gone is not None and z <= 0.0:
            break
        t += DT_NS
    summary = {
        "scenario": sc.name, "seed": seed, "success": goal_t is not None and not collided, "collision": collided,
        "collisions": int(collided), "goal_reached": goal_t is not None,
        "time_to_goal_s": None if goal_t is None else goal_t / 1e9, "sim_time_s": t / 1e9, "wall_time_s": 0.01,
        "real_time_factor": 100.0, "stack_exit_code": -9 if stack_gone is not None else 0,
        "trajectory_digest": digest.hexdigest(), "start_enu": list(world.start_enu_m),
        "goal_enu": list(world.goal_enu_m), "goal_radius_m": sc.goal_radius_m, "error": None,
    }
    record = rec.close(summary)
    del events
    return FlightResult(summary=summary, out_dir=opt.out_dir, record=record, world=world)
