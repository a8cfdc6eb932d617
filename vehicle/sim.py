"""The simulation: one PyBullet client (DIRECT) holding a world, the quadrotor, its sensors and rig.

Clock: integer nanoseconds; one physics tick is ``physics_dt_ns = 1e9 / physics_rate_hz``. A
rate that does not divide 1e9 ns, or is below 240 Hz, is rejected when the config is built.

Each tick (:meth:`Simulation.step`): lagged motor thrusts, drag and ground effect are applied
as an external wrench at the COM, moving obstacles are moved kinematically to the new time,
PyBullet advances one fixed step, the clock advances, the state is read once and cached, and
contacts are collected.

Collision rule (:meth:`Simulation.collisions`):

* any contact between the vehicle and an obstacle is a collision;
* a contact with the ground is a collision when the vehicle's speed (the larger of this and the
  previous tick) exceeds ``collision.ground_contact_speed_mps`` (default 1.0 m/s, above PX4's
  0.7 m/s landing speed) or its tilt exceeds ``collision.ground_contact_max_tilt_deg`` (35°):
  a gentle take-off or landing touches the ground without colliding, a crash or a tip-over
  does not. Take-off/landing needs no phase flag from the harness.

Clearance (:meth:`Simulation.min_clearance_m`): the distance from the vehicle's collision
shape (hub + propeller discs) to the nearest obstacle surface (ground excluded). Obstacles
closer than ``collision.clearance_cap_m`` (judged analytically from the bounding sphere) are
measured exactly with ``p.getClosestPoints``; if none is that close the analytic lower bound
(≥ the cap) is returned. ``min_clearance_seen_m`` keeps the running minimum sampled at
``collision.clearance_rate_hz``.
"""

from __future__ import annotations

import contextlib
import hashlib
import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import pybullet as p
from numpy.typing import ArrayLike, NDArray
from pydantic import Field, field_validator

from vehicle.config import StrictModel, load_yaml_model
from vehicle.errors import ConfigError, SimulationError
from vehicle.geometry import ShapeArrays
from vehicle.quad import GRAVITY_MPS2, QuadParams, Quadrotor, load_quad_params
from vehicle.rig import RigConfig, StereoRig
from vehicle.scene import Scene, build_scene
from vehicle.sensors import (
    BaroConfig,
    Barometer,
    Imu,
    ImuConfig,
    PositionSensor,
    PositionSensorConfig,
    period_ns,
)
from vehicle.worlds import World, generate_world, world_preset

F64 = NDArray[np.float64]
NS_PER_S = 1_000_000_000
MIN_PHYSICS_RATE_HZ = 240


def check_physics_rate(rate_hz: int) -> int:
    """The tick in ns of a physics rate; rejects rates below 240 Hz or that do not divide 1e9 ns."""
    if rate_hz < MIN_PHYSICS_RATE_HZ:
        raise ConfigError(f"physics_rate_hz={rate_hz}: must be >= {MIN_PHYSICS_RATE_HZ} Hz")
    if NS_PER_S % rate_hz:
        raise ConfigError(
            f"physics_rate_hz={rate_hz}: 1e9 ns / {rate_hz} is not a whole number of nanoseconds; "
            f"use a divisor of 1e9 such as 250, 400, 500 or 1000"
        )
    return NS_PER_S // rate_hz


class CollisionConfig(StrictModel):
    ground_contact_speed_mps: float = Field(default=1.0, gt=0)
    ground_contact_max_tilt_deg: float = Field(default=35.0, gt=0, le=180)
    clearance_cap_m: float = Field(default=3.0, gt=0)
    clearance_rate_hz: int = Field(default=50, ge=0)  # 0: do not track min_clearance_seen_m


class SimConfig(StrictModel):
    """Everything about the simulated vehicle (the world is separate: :class:`~vehicle.worlds.WorldSpec`)."""

    physics_rate_hz: int = 250
    quad: str = "quad_x_1200g"  # preset name in fixtures/vehicle or a YAML path
    rig: RigConfig = RigConfig()
    imu: ImuConfig = ImuConfig()
    position: PositionSensorConfig = PositionSensorConfig()
    baro: BaroConfig = BaroConfig()
    collision: CollisionConfig = CollisionConfig()
    wind_enu_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    initial_yaw_rad: float | None = None  # ENU yaw at the start; None: face the goal

    @field_validator("physics_rate_hz")
    @classmethod
    def _rate(cls, v: int) -> int:
        try:
            check_physics_rate(v)
        except ConfigError as err:
            raise ValueError(str(err)) from err
        return v

    @staticmethod
    def from_yaml(path: str | Path) -> SimConfig:
        return load_yaml_model(SimConfig, path)


@dataclass(frozen=True)
class TrueState:
    time_ns: int
    position_enu_m: F64
    velocity_enu_mps: F64
    quat_xyzw: F64  # body FLU -> ENU
    angular_velocity_flu_radps: F64

    def to_array(self) -> F64:
        """(time_s, pos 3, vel 3, quat 4, omega 3): 14 float64 values."""
        return np.concatenate([[self.time_ns / NS_PER_S], self.position_enu_m, self.velocity_enu_mps,
                               self.quat_xyzw, self.angular_velocity_flu_radps])


def trajectory_digest(states: Iterable[TrueState]) -> str:
    """sha256 over the bytes of every state (time_ns as int64, then the float64 values)."""
    h = hashlib.sha256()
    for s in states:
        h.update(np.int64(s.time_ns).tobytes())
        h.update(np.ascontiguousarray(s.to_array()[1:]).tobytes())
    return h.hexdigest()


@dataclass(frozen=True)
class Contact:
    time_ns: int
    kind: Literal["obstacle", "ground"]
    obstacle_index: int | None  # index into world.obstacles (None for the ground)
    role: str  # the obstacle's role ("tree", "wall", ...) or "ground"
    position_enu_m: F64  # a contact point on the vehicle
    normal_enu: F64  # from the obstacle toward the vehicle
    penetration_m: float  # >= 0
    speed_mps: float  # vehicle speed at contact


class Simulation:
    """A world with one quadrotor in its own PyBullet DIRECT client. Use as a context manager or call close()."""

    def __init__(self, config: SimConfig | None = None, world: World | None = None, seed: int = 0) -> None:
        self.config = config or SimConfig()
        self.physics_dt_ns = check_physics_rate(self.config.physics_rate_hz)
        self.world = world if world is not None else generate_world(world_preset("forest_25"), seed)
        self.seed = int(seed)
        self._dt = self.physics_dt_ns / NS_PER_S
        self._time_ns = 0
        self.tick = 0
        self._closed = True
        params = load_quad_params(self.config.quad)

        self._cid = p.connect(p.DIRECT)
        if self._cid < 0:
            raise SimulationError("cannot connect to PyBullet (DIRECT)")
        self._closed = False
        try:
            p.resetSimulation(physicsClientId=self._cid)
            p.setGravity(0.0, 0.0, -GRAVITY_MPS2, physicsClientId=self._cid)
            p.setPhysicsEngineParameter(fixedTimeStep=self._dt, numSubSteps=0, deterministicOverlappingPairs=1,
                                        physicsClientId=self._cid)
            self.scene: Scene = build_scene(self._cid, self.world)
            start = np.asarray(self.world.start_enu_m, dtype=float)
            goal = np.asarray(self.world.goal_enu_m, dtype=float)
            yaw = self.config.initial_yaw_rad
            if yaw is None:
                yaw = math.atan2(goal[1] - start[1], goal[0] - start[0])
            start[2] = params.hub_half_extents_m[2] + 1e-3
            q0 = np.array(p.getQuaternionFromEuler([0.0, 0.0, yaw]))
            self.quad = Quadrotor(self._cid, params, self._dt, start, q0)
        except Exception:
            self.close()
            raise
        self._shapes = ShapeArrays.from_obstacles(self.world.obstacles, 0)
        self._moving = [(i, self.scene.obstacle_ids[i], self.world.obstacles[i]) for i in self.world.moving_obstacles]
        self._cap_rows = {int(obs_i): k for k, obs_i in enumerate(self._shapes.cap_idx)}
        self._wind = np.asarray(self.config.wind_enu_mps, dtype=float)
        self._read_state()
        self._prev_vel = self._vel.copy()
        self._prev_speed = 0.0
        self._accel = np.zeros(3)
        self._contacts: list[Contact] = []
        self._last_step_first = 0
        self._last_step_t0 = 0
        col = self.config.collision
        self._clear_period = period_ns(col.clearance_rate_hz, self.physics_dt_ns, "collision.clearance") \
            if col.clearance_rate_hz else 0
        self.min_clearance_seen_m = math.inf
        self._clearance_at: tuple[int, float] | None = None  # (tick, min_clearance_m) of the last query

        ss = np.random.SeedSequence(self.seed).spawn(3)
        self.imu = Imu(self, self.config.imu, np.random.default_rng(ss[0]))
        self.gps = PositionSensor(self, self.config.position, np.random.default_rng(ss[1]))
        self.baro = Barometer(self, self.config.baro, np.random.default_rng(ss[2]))
        self.rig: StereoRig = self.config.rig.build()
        self._collect_contacts()

    # ---- clock and state --------------------------------------------------------------------
    @property
    def time_ns(self) -> int:
        return self._time_ns

    @property
    def client_id(self) -> int:
        return self._cid

    def _read_state(self) -> None:
        cid, b = self._cid, self.quad.body_id
        pos, orn = p.getBasePositionAndOrientation(b, physicsClientId=cid)
        lin, ang = p.getBaseVelocity(b, physicsClientId=cid)
        self._pos = np.array(pos)
        self._quat = np.array(orn)
        self._rot = np.array(p.getMatrixFromQuaternion(orn)).reshape(3, 3)
        self._vel = np.array(lin)
        self._omega_w = np.array(ang)

    def true_state(self) -> TrueState:
        return TrueState(self._time_ns, self._pos.copy(), self._vel.copy(), self._quat.copy(),
                         self._rot.T @ self._omega_w)

    def body_pose(self) -> tuple[F64, F64]:
        """(position ENU, R_enu_flu) now."""
        return self._pos.copy(), self._rot.copy()

    def _sensor_truth(self) -> tuple[F64, F64, F64, F64, F64]:
        f_flu = self._rot.T @ (self._accel + np.array([0.0, 0.0, GRAVITY_MPS2]))
        return self._pos, self._vel, f_flu, self._rot.T @ self._omega_w, self._rot

    @property
    def params(self) -> QuadParams:
        return self.quad.params

    # ---- stepping -----------------------------------------------------------------------------
    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics ticks (contacts of all of them are kept for :meth:`collisions`)."""
        if self._closed:
            raise SimulationError("step() on a closed Simulation")
        if n < 0:
            raise SimulationError(f"step(n={n}): n must be >= 0")
        self._last_step_first = len(self._contacts)
        self._last_step_t0 = self._time_ns
        cid, body = self._cid, self.quad.body_id
        for _ in range(n):
            force_b, torque_b = self.quad.wrench_body(self._rot, self._vel, self._rot.T @ self._omega_w,
                                                      float(self._pos[2]), self._wind)
            p.applyExternalForce(body, -1, (self._rot @ force_b).tolist(), self._pos.tolist(), p.WORLD_FRAME,
                                 physicsClientId=cid)
            p.applyExternalTorque(body, -1, (self._rot @ torque_b).tolist(), p.WORLD_FRAME, physicsClientId=cid)
            t_next = self._time_ns + self.physics_dt_ns
            for _i, bid, obs in self._moving:
                p.resetBasePositionAndOrientation(bid, obs.position_at(t_next).tolist(), [0, 0, 0, 1],
                                                  physicsClientId=cid)
            p.stepSimulation(physicsClientId=cid)
            self._time_ns = t_next
            self.tick += 1
            self._prev_speed = float(np.linalg.norm(self._vel))
            self._prev_vel = self._vel
            self._read_state()
            self._accel = (self._vel - self._prev_vel) / self._dt
            self._collect_contacts()
            if self._clear_period and self._time_ns % self._clear_period == 0:
                c = self.min_clearance_m()
                if c < self.min_clearance_seen_m:
                    self.min_clearance_seen_m = c

    def reset_pose(self, position_enu_m: ArrayLike, quat_xyzw: ArrayLike = (0.0, 0.0, 0.0, 1.0),
                   velocity_enu_mps: ArrayLike = (0.0, 0.0, 0.0), angular_velocity_enu_radps: ArrayLike = (0.0, 0.0, 0.0)) -> None:
        """Teleport the vehicle (kinematic playback, test set-up). Does not advance time."""
        cid, b = self._cid, self.quad.body_id
        p.resetBasePositionAndOrientation(b, list(map(float, np.asarray(position_enu_m))),
                                          list(map(float, np.asarray(quat_xyzw))), physicsClientId=cid)
        p.resetBaseVelocity(b, list(map(float, np.asarray(velocity_enu_mps))),
                            list(map(float, np.asarray(angular_velocity_enu_radps))), physicsClientId=cid)
        self._read_state()
        self._prev_vel = self._vel.copy()
        self._accel = np.zeros(3)
        self._clearance_at = None  # the pose changed without a tick

    # ---- collisions and clearance -------------------------------------------------------------
    def _collect_contacts(self) -> None:
        pts = p.getContactPoints(bodyA=self.quad.body_id, physicsClientId=self._cid)
        if not pts:
            return
        speed = max(self._prev_speed, float(np.linalg.norm(self._vel)))
        best: dict[int, tuple] = {}
        for c in pts:
            other = c[2]
            if other not in best or c[8] < best[other][8]:
                best[other] = c
        col = self.config.collision
        for other, c in sorted(best.items()):
            if other == self.scene.ground_id:
                tilt = math.degrees(math.acos(max(-1.0, min(1.0, float(self._rot[2, 2])))))
                if speed <= col.ground_contact_speed_mps and tilt <= col.ground_contact_max_tilt_deg:
                    continue
                kind: Literal["obstacle", "ground"] = "ground"
                idx: int | None = None
                role = "ground"
            else:
                kind, idx = "obstacle", self.scene.body_to_obstacle.get(other)
                role = self.world.obstacles[idx].role if idx is not None else "unknown"
            # PyBullet's contactNormalOnB points from B toward A (the vehicle).
            self._contacts.append(Contact(self._time_ns, kind, idx, role, np.array(c[5]), np.array(c[7]),
                                          max(0.0, -float(c[8])), speed))

    def collisions(self, since_ns: int | None = None) -> list[Contact]:
        """Collisions during the last :meth:`step` call (all its ticks), or all since ``since_ns``."""
        if since_ns is None:
            return list(self._contacts[self._last_step_first:])
        return [c for c in self._contacts if c.time_ns >= since_ns]

    @property
    def collision_count(self) -> int:
        return len(self._contacts)

    def min_clearance_m(self) -> float:
        """Distance from the vehicle's collision shape to the nearest obstacle now (m; 0 or less in contact).

        Computed once per tick: the clearance tracking in :meth:`step` and a caller's record at the
        same tick (the runner records it at 50 Hz, on the same ticks) share one query."""
        if self._clearance_at is not None and self._clearance_at[0] == self.tick:
            return self._clearance_at[1]
        c = self._min_clearance_now()
        self._clearance_at = (self.tick, c)
        return c

    def _min_clearance_now(self) -> float:
        shapes = self._shapes
        if self._moving:
            cap_c = shapes.cap_c.copy()
            for i, _bid, obs in self._moving:
                cap_c[self._cap_rows[i]] = obs.position_at(self._time_ns)
            shapes = shapes.with_capsules_at(cap_c)
        d, idx = shapes.distances(self._pos)
        if not len(d):
            return math.inf
        lower = d - self.quad.params.envelope_radius_m
        cap = self.config.collision.clearance_cap_m
        near = np.nonzero(lower < cap)[0]
        if not len(near):
            return float(lower.min())
        best = cap
        for k in near:
            res = p.getClosestPoints(self.quad.body_id, self.scene.obstacle_ids[int(idx[k])], cap,
                                     physicsClientId=self._cid)
            for r in res:
                best = min(best, float(r[8]))
        far = np.delete(lower, near)
        return float(min(best, far.min())) if len(far) else float(best)

    # ---- lifetime -----------------------------------------------------------------------------
    def close(self) -> None:
        if not self._closed:
            self._closed = True
            with contextlib.suppress(p.error):
                p.disconnect(physicsClientId=self._cid)

    def __enter__(self) -> Simulation:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        with contextlib.suppress(Exception):
            self.close()
