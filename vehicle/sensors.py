"""Seeded sensors: IMU (noise + bias random walk), position (GPS/vision-like) and barometer.

Each sensor has its own rate; ``sample()`` returns ``None`` unless the current sim tick is a
multiple of its period (a rate whose period is not a multiple of the physics tick is rejected
when the simulation is built). Calling ``sample()`` twice at one tick returns the same sample
(noise is drawn once per due tick), so the result does not depend on how often it is polled.
Each sensor draws from its own ``np.random.Generator`` spawned from the simulation seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from vehicle.config import StrictModel
from vehicle.errors import ConfigError

NS_PER_S = 1_000_000_000
SEA_LEVEL_PRESSURE_PA = 101_325.0

F64 = NDArray[np.float64]


class ImuConfig(StrictModel):
    rate_hz: int = Field(default=250, gt=0)
    accel_noise_std_mps2: float = Field(default=0.05, ge=0)   # white noise per sample
    gyro_noise_std_radps: float = Field(default=0.005, ge=0)  # white noise per sample
    accel_bias_init_std_mps2: float = Field(default=0.05, ge=0)  # initial bias, drawn once per axis
    gyro_bias_init_std_radps: float = Field(default=0.002, ge=0)
    accel_bias_walk_mps2_per_sqrt_s: float = Field(default=0.001, ge=0)  # bias random walk
    gyro_bias_walk_radps_per_sqrt_s: float = Field(default=0.0001, ge=0)


class PositionSensorConfig(StrictModel):
    rate_hz: int = Field(default=10, gt=0)
    horizontal_std_m: float = Field(default=0.1, ge=0)
    vertical_std_m: float = Field(default=0.15, ge=0)
    velocity_std_mps: float = Field(default=0.05, ge=0)


class BaroConfig(StrictModel):
    rate_hz: int = Field(default=50, gt=0)
    altitude_noise_std_m: float = Field(default=0.1, ge=0)
    altitude_bias_std_m: float = Field(default=0.2, ge=0)  # constant offset drawn once
    ground_altitude_amsl_m: float = 0.0  # altitude above sea level of the world's z = 0


@dataclass(frozen=True)
class ImuSample:
    time_ns: int
    accel_flu_mps2: F64  # specific force (gravity reaction included: +9.81 z when at rest)
    gyro_flu_radps: F64


@dataclass(frozen=True)
class PositionSample:
    time_ns: int
    position_enu_m: F64
    velocity_enu_mps: F64
    std_m: F64  # (east, north, up) 1-sigma of position_enu_m


@dataclass(frozen=True)
class BaroSample:
    time_ns: int
    altitude_m: float  # above the world's z = 0, noisy
    pressure_pa: float  # ISA pressure at the noisy AMSL altitude


class KinematicsSource(Protocol):
    """What a sensor reads from the simulation (implemented by :class:`~vehicle.sim.Simulation`)."""

    @property
    def time_ns(self) -> int: ...

    @property
    def physics_dt_ns(self) -> int: ...

    def _sensor_truth(self) -> tuple[F64, F64, F64, F64, F64]:
        """(position ENU, velocity ENU, specific force FLU, angular velocity FLU, R_enu_flu)."""
        ...


def period_ns(rate_hz: int, physics_dt_ns: int, what: str) -> int:
    """Period of a rate in ns; it must be a whole number of physics ticks."""
    if NS_PER_S % rate_hz:
        raise ConfigError(f"{what}: rate_hz={rate_hz} does not divide 1e9 ns")
    per = NS_PER_S // rate_hz
    if per % physics_dt_ns:
        raise ConfigError(
            f"{what}: rate_hz={rate_hz} (period {per} ns) is not a whole number of physics ticks "
            f"({physics_dt_ns} ns)"
        )
    return per


class _Sensor:
    def __init__(self, src: KinematicsSource, rate_hz: int, rng: np.random.Generator, what: str) -> None:
        self._src = src
        self.period_ns = period_ns(rate_hz, src.physics_dt_ns, what)
        self._rng = rng
        self._last_t: int | None = None

    def due(self) -> bool:
        return self._src.time_ns % self.period_ns == 0


class Imu(_Sensor):
    def __init__(self, src: KinematicsSource, cfg: ImuConfig, rng: np.random.Generator) -> None:
        super().__init__(src, cfg.rate_hz, rng, "imu")
        self.cfg = cfg
        self.accel_bias_mps2 = rng.normal(0.0, cfg.accel_bias_init_std_mps2, 3)
        self.gyro_bias_radps = rng.normal(0.0, cfg.gyro_bias_init_std_radps, 3)
        self._last: ImuSample | None = None

    def sample(self) -> ImuSample | None:
        t = self._src.time_ns
        if not self.due():
            return None
        if self._last is not None and self._last.time_ns == t:
            return self._last
        c, r = self.cfg, self._rng
        sq = math.sqrt(self.period_ns / NS_PER_S)
        self.accel_bias_mps2 = self.accel_bias_mps2 + r.normal(0.0, c.accel_bias_walk_mps2_per_sqrt_s * sq, 3)
        self.gyro_bias_radps = self.gyro_bias_radps + r.normal(0.0, c.gyro_bias_walk_radps_per_sqrt_s * sq, 3)
        _, _, f_flu, w_flu, _ = self._src._sensor_truth()
        acc = f_flu + self.accel_bias_mps2 + r.normal(0.0, c.accel_noise_std_mps2, 3)
        gyr = w_flu + self.gyro_bias_radps + r.normal(0.0, c.gyro_noise_std_radps, 3)
        self._last = ImuSample(t, acc, gyr)
        return self._last


class PositionSensor(_Sensor):
    def __init__(self, src: KinematicsSource, cfg: PositionSensorConfig, rng: np.random.Generator) -> None:
        super().__init__(src, cfg.rate_hz, rng, "position")
        self.cfg = cfg
        self._std = np.array([cfg.horizontal_std_m, cfg.horizontal_std_m, cfg.vertical_std_m])
        self._last: PositionSample | None = None

    def sample(self) -> PositionSample | None:
        t = self._src.time_ns
        if not self.due():
            return None
        if self._last is not None and self._last.time_ns == t:
            return self._last
        pos, vel, _, _, _ = self._src._sensor_truth()
        r = self._rng
        self._last = PositionSample(
            t,
            pos + r.normal(0.0, 1.0, 3) * self._std,
            vel + r.normal(0.0, self.cfg.velocity_std_mps, 3),
            self._std.copy(),
        )
        return self._last


def isa_pressure_pa(altitude_amsl_m: float) -> float:
    """International Standard Atmosphere pressure (troposphere)."""
    return SEA_LEVEL_PRESSURE_PA * (1.0 - 2.25577e-5 * altitude_amsl_m) ** 5.25588


class Barometer(_Sensor):
    def __init__(self, src: KinematicsSource, cfg: BaroConfig, rng: np.random.Generator) -> None:
        super().__init__(src, cfg.rate_hz, rng, "baro")
        self.cfg = cfg
        self.bias_m = float(rng.normal(0.0, cfg.altitude_bias_std_m))
        self._last: BaroSample | None = None

    def sample(self) -> BaroSample | None:
        t = self._src.time_ns
        if not self.due():
            return None
        if self._last is not None and self._last.time_ns == t:
            return self._last
        pos, _, _, _, _ = self._src._sensor_truth()
        alt = float(pos[2]) + self.bias_m + float(self._rng.normal(0.0, self.cfg.altitude_noise_std_m))
        self._last = BaroSample(t, alt, isa_pressure_pa(alt + self.cfg.ground_altitude_amsl_m))
        return self._last
