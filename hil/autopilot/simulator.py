"""What the autopilot reads of the simulation: a typed Protocol instead of ``Any``.

``vehicle.sim.Simulation`` satisfies it (mypy checks that where the autopilot is built); so
can a test double.  Everything is read-only but ``quad.set_motor_commands`` and ``step``.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]


class QuadParamsLike(Protocol):
    @property
    def motor_positions_flu_m(self) -> F64: ...
    @property
    def inertia(self) -> F64: ...
    @property
    def spin_dirs(self) -> F64: ...
    @property
    def max_thrust_per_motor_n(self) -> float: ...
    @property
    def k_torque_m(self) -> float: ...
    @property
    def hover_command(self) -> float: ...


class QuadLike(Protocol):
    @property
    def params(self) -> QuadParamsLike: ...
    def set_motor_commands(self, u: ArrayLike) -> None: ...


class ImuSampleLike(Protocol):
    @property
    def accel_flu_mps2(self) -> F64: ...
    @property
    def gyro_flu_radps(self) -> F64: ...


class PositionSampleLike(Protocol):
    @property
    def position_enu_m(self) -> F64: ...
    @property
    def velocity_enu_mps(self) -> F64: ...
    @property
    def std_m(self) -> F64: ...


class BaroSampleLike(Protocol):
    @property
    def altitude_m(self) -> float: ...


class ImuLike(Protocol):
    def sample(self) -> ImuSampleLike | None: ...


class PositionSensorLike(Protocol):
    def sample(self) -> PositionSampleLike | None: ...


class BaroLike(Protocol):
    def sample(self) -> BaroSampleLike | None: ...


class TrueStateLike(Protocol):
    @property
    def position_enu_m(self) -> F64: ...
    @property
    def quat_xyzw(self) -> F64: ...


class SimulatorLike(Protocol):
    """The simulation as the autopilot uses it: clock, airframe, motors, sensors, and the
    true pose once at start (the EKF origin) and for the emulated heading sensor."""

    @property
    def time_ns(self) -> int: ...
    @property
    def quad(self) -> QuadLike: ...
    @property
    def imu(self) -> ImuLike: ...
    @property
    def gps(self) -> PositionSensorLike: ...
    @property
    def baro(self) -> BaroLike: ...
    def true_state(self) -> TrueStateLike: ...
    def step(self) -> None: ...
