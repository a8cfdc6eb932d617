"""The quadrotor: parameters (validated YAML preset), PyBullet body, motors and aerodynamics.

Model (all in SI units, body frame FLU):

* Motors: PX4 quad-X order, indices 0..3 = PX4 motors 1..4:
  0 front-right (CCW), 1 rear-left (CCW), 2 front-left (CW), 3 rear-right (CW).
  ``spin_dirs`` is +1 for CCW seen from above (rotor angular velocity along +z FLU).
* Command ``u_i`` in [0, 1] is normalised thrust: ``T_cmd_i = u_i * max_thrust_per_motor_n``
  (values outside [0, 1] saturate, as a real ESC does; NaN or a wrong shape is an error).
* First-order thrust lag, discretised exactly: ``T += (T_cmd - T) * (1 - exp(-dt / tau_motor_s))``.
* Yaw reaction torque of rotor i: ``-spin_dirs[i] * k_torque_m * T_i`` about +z (a CCW rotor
  yaws the body clockwise seen from above, i.e. nose right; PX4 speeds up motors 1 and 2
  to yaw right).
* Drag: ``F = -c_lin * v_air`` (body axes), ``tau = -c_rot * omega`` (body axes).
* Ground effect (optional): Cheeseman–Bennett ``T_IGE / T = 1 / (1 - (R / 4z)^2)``, z the prop
  plane height above the ground (flat ground at z = 0), with z clamped to >= R/2 (gain <= 4/3).
* Collision shape: the hub box plus four flat cylinders, one per propeller disc (the discs,
  not only the hub, touch obstacles). The body has no visual shape, so the cameras do not
  see it.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pybullet as p
from numpy.typing import ArrayLike, NDArray
from pydantic import Field, model_validator

from vehicle.config import StrictModel, load_yaml_model, resolve_preset
from vehicle.errors import SimulationError

GRAVITY_MPS2 = 9.81

# PX4 quad-X: (x sign, y sign) of motors 1..4 in FLU and their spin (+1 CCW seen from above).
_PX4_QUAD_X_SIGNS = ((1.0, -1.0), (-1.0, 1.0), (1.0, 1.0), (-1.0, -1.0))
_PX4_QUAD_X_SPIN = (1.0, 1.0, -1.0, -1.0)

Vec3 = tuple[float, float, float]


class QuadParams(StrictModel):
    """Physical parameters of the quadrotor (one YAML preset in ``fixtures/vehicle``)."""

    name: str
    mass_kg: float = Field(gt=0)
    inertia_diag_kgm2: tuple[float, float, float]
    arm_m: float = Field(gt=0)
    prop_radius_m: float = Field(gt=0)
    hub_half_extents_m: tuple[float, float, float]
    prop_height_m: float = Field(ge=0)
    max_thrust_per_motor_n: float = Field(gt=0)
    k_torque_m: float = Field(gt=0)
    tau_motor_s: float = Field(gt=0)
    drag_linear_n_per_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    drag_rotational_nm_per_radps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    ground_effect: bool = True

    @model_validator(mode="after")
    def _check(self) -> QuadParams:
        if min(self.inertia_diag_kgm2) <= 0:
            raise ValueError("inertia_diag_kgm2: every principal moment must be > 0")
        ixx, iyy, izz = self.inertia_diag_kgm2
        if ixx + iyy < izz or ixx + izz < iyy or iyy + izz < ixx:
            raise ValueError("inertia_diag_kgm2: violates the triangle inequality of a rigid body")
        if min(self.hub_half_extents_m) <= 0:
            raise ValueError("hub_half_extents_m: every half extent must be > 0")
        if min(self.drag_linear_n_per_mps) < 0 or min(self.drag_rotational_nm_per_radps) < 0:
            raise ValueError("drag coefficients must be >= 0")
        # Adjacent rotors are arm*sqrt(2) apart: their discs must not overlap.
        if 2 * self.prop_radius_m >= self.arm_m * math.sqrt(2):
            raise ValueError("prop_radius_m: adjacent propeller discs overlap for this arm_m")
        if self.thrust_to_weight <= 1.0:
            raise ValueError(
                f"max_thrust_per_motor_n: thrust-to-weight {self.thrust_to_weight:.2f} <= 1, cannot hover"
            )
        return self

    # --- derived quantities (the names hil/ uses) ---------------------------------------------
    @property
    def inertia(self) -> NDArray[np.float64]:
        """3×3 inertia tensor (kg m², FLU, principal axes)."""
        return np.diag(np.asarray(self.inertia_diag_kgm2, dtype=float))

    @property
    def motor_positions_flu_m(self) -> NDArray[np.float64]:
        """4×3 rotor positions (PX4 order), in the prop plane."""
        d = self.arm_m / math.sqrt(2.0)
        return np.array([[sx * d, sy * d, self.prop_height_m] for sx, sy in _PX4_QUAD_X_SIGNS])

    @property
    def spin_dirs(self) -> NDArray[np.float64]:
        """+1 CCW seen from above, −1 CW (PX4 order)."""
        return np.array(_PX4_QUAD_X_SPIN)

    @property
    def thrust_to_weight(self) -> float:
        return 4 * self.max_thrust_per_motor_n / (self.mass_kg * GRAVITY_MPS2)

    @property
    def hover_command(self) -> float:
        """Normalised command of each motor that balances gravity (out of ground effect)."""
        return self.mass_kg * GRAVITY_MPS2 / (4 * self.max_thrust_per_motor_n)

    @property
    def envelope_radius_m(self) -> float:
        """Radius of the sphere about the COM that contains the whole collision shape."""
        hx, hy, hz = self.hub_half_extents_m
        r_props = math.hypot(self.arm_m + self.prop_radius_m, self.prop_height_m + 0.01)
        return max(r_props, math.sqrt(hx * hx + hy * hy + hz * hz))


def load_quad_params(name_or_path: str | Path = "quad_x_1200g") -> QuadParams:
    """A preset from ``fixtures/vehicle/<name>.yaml`` or any YAML path."""
    return load_yaml_model(QuadParams, resolve_preset(name_or_path))


class Quadrotor:
    """The PyBullet body of the quadrotor and its actuator state. Created by :class:`~vehicle.sim.Simulation`."""

    PROP_DISC_THICKNESS_M = 0.02

    def __init__(
        self,
        client_id: int,
        params: QuadParams,
        physics_dt_s: float,
        position_enu_m: ArrayLike,
        quat_xyzw: ArrayLike,
    ) -> None:
        self.params = params
        self._cid = client_id
        self._dt = physics_dt_s
        self._alpha = 1.0 - math.exp(-physics_dt_s / params.tau_motor_s)
        self._cmd = np.zeros(4)
        self.motor_thrusts_n = np.zeros(4)  # current (lagged) thrust of each rotor
        self._r = params.motor_positions_flu_m
        self._spin = params.spin_dirs
        self._drag_lin = np.asarray(params.drag_linear_n_per_mps, dtype=float)
        self._drag_rot = np.asarray(params.drag_rotational_nm_per_radps, dtype=float)

        hub = list(params.hub_half_extents_m)
        shapes = [p.GEOM_BOX] + [p.GEOM_CYLINDER] * 4
        radii = [0.0] + [params.prop_radius_m] * 4
        lengths = [0.0] + [self.PROP_DISC_THICKNESS_M] * 4
        half_extents = [hub] + [[0.0, 0.0, 0.0]] * 4
        positions = [[0.0, 0.0, 0.0]] + [list(map(float, r)) for r in self._r]
        try:
            col = p.createCollisionShapeArray(
                shapeTypes=shapes,
                radii=radii,
                halfExtents=half_extents,
                lengths=lengths,
                collisionFramePositions=positions,
                physicsClientId=client_id,
            )
            # Without a visual shape PyBullet would render the collision shape; a tiny sphere at
            # the COM (inside the hub, behind the cameras) keeps the body out of the images.
            vis = p.createVisualShape(p.GEOM_SPHERE, radius=1e-4, physicsClientId=client_id)
            self.body_id = p.createMultiBody(
                baseMass=params.mass_kg,
                baseCollisionShapeIndex=col,
                baseVisualShapeIndex=vis,
                basePosition=list(map(float, np.asarray(position_enu_m))),
                baseOrientation=list(map(float, np.asarray(quat_xyzw))),
                physicsClientId=client_id,
            )
            p.changeDynamics(
                self.body_id,
                -1,
                localInertiaDiagonal=list(params.inertia_diag_kgm2),
                linearDamping=0.0,
                angularDamping=0.0,
                lateralFriction=0.8,
                restitution=0.0,
                physicsClientId=client_id,
            )
        except p.error as err:
            raise SimulationError(f"cannot create the quadrotor body: {err}") from err

    @property
    def motor_commands(self) -> NDArray[np.float64]:
        """The last normalised commands (after saturation to [0, 1])."""
        return self._cmd.copy()

    def set_motor_commands(self, u: ArrayLike) -> None:
        """Normalised thrust commands, shape (4,), PX4 motor order; saturated to [0, 1]."""
        a = np.asarray(u, dtype=float)
        if a.shape != (4,):
            raise SimulationError(f"set_motor_commands: expected shape (4,), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise SimulationError(f"set_motor_commands: non-finite command {a.tolist()}")
        self._cmd = np.clip(a, 0.0, 1.0)

    def reset_actuators(self, command: float = 0.0) -> None:
        """Set commands and lagged thrusts to ``command`` at once (e.g. start in hover)."""
        self._cmd = np.full(4, float(command))
        self.motor_thrusts_n = self._cmd * self.params.max_thrust_per_motor_n

    def wrench_body(
        self, rot_enu_flu: NDArray[np.float64], vel_enu: NDArray[np.float64], omega_flu: NDArray[np.float64],
        height_m: float, wind_enu: NDArray[np.float64],
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Advance the motor lag by one tick and return (force, torque) in body FLU at the COM."""
        pr = self.params
        self.motor_thrusts_n += (self._cmd * pr.max_thrust_per_motor_n - self.motor_thrusts_n) * self._alpha
        thrust = self.motor_thrusts_n
        if pr.ground_effect:
            z = max(height_m + pr.prop_height_m, pr.prop_radius_m / 2.0)
            k = pr.prop_radius_m / (4.0 * z)
            thrust = thrust / (1.0 - k * k)
        total = float(thrust.sum())
        v_air_b = rot_enu_flu.T @ (vel_enu - wind_enu)
        force = np.array([0.0, 0.0, total]) - self._drag_lin * v_air_b
        rx, ry = self._r[:, 0], self._r[:, 1]
        # r x (0, 0, T) = (ry*T, -rx*T, 0)
        torque = np.array(
            [
                float(np.dot(ry, thrust)),
                float(-np.dot(rx, thrust)),
                float(-np.dot(self._spin, thrust)) * pr.k_torque_m,
            ]
        )
        torque -= self._drag_rot * omega_flu
        return force, torque

    def describe(self) -> dict[str, Any]:
        return {"name": self.params.name, "body_id": self.body_id}
