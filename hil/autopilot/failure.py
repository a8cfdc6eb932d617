"""Failure injection: MAV_CMD_INJECT_FAILURE (PX4: gated by SYS_FAILURE_EN) on the sensors
the estimator reads, the motors and the MAVLink link, plus units handled elsewhere
(``register``: the runner's camera units)."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from pymavlink.dialects.v20 import common as M

from hil.autopilot.commander import (
    ACCEPTED,
    DENIED,
    FAILED,
    SEV_CRITICAL,
    SEV_INFO,
    SEV_WARNING,
    UNSUPPORTED,
)
from hil.autopilot.params import Params

FailureHandler = Callable[[int, int, float], bool]
EmitFn = Callable[[int, str, int], None]

# MAV_CMD_INJECT_FAILURE units the emulator handles itself.
UNIT_GYRO = M.FAILURE_UNIT_SENSOR_GYRO
UNIT_ACCEL = M.FAILURE_UNIT_SENSOR_ACCEL
UNIT_MAG = M.FAILURE_UNIT_SENSOR_MAG
UNIT_BARO = M.FAILURE_UNIT_SENSOR_BARO
UNIT_GPS = M.FAILURE_UNIT_SENSOR_GPS
UNIT_MOTOR = M.FAILURE_UNIT_SYSTEM_MOTOR
UNIT_MAVLINK = M.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL
SENSOR_UNITS = (UNIT_GYRO, UNIT_ACCEL, UNIT_MAG, UNIT_BARO, UNIT_GPS)
F_OK, F_OFF, F_STUCK, F_GARBAGE = M.FAILURE_TYPE_OK, M.FAILURE_TYPE_OFF, M.FAILURE_TYPE_STUCK, M.FAILURE_TYPE_GARBAGE
SENSOR_TYPES = (F_OK, F_OFF, F_STUCK, F_GARBAGE)
SUPPORTED: dict[int, tuple[int, ...]] = {
    UNIT_GYRO: SENSOR_TYPES,
    UNIT_ACCEL: SENSOR_TYPES,
    UNIT_MAG: SENSOR_TYPES,
    UNIT_BARO: SENSOR_TYPES,
    UNIT_GPS: SENSOR_TYPES,
    UNIT_MOTOR: (F_OK, F_OFF),
    UNIT_MAVLINK: (F_OK, F_OFF),
}


class FailureInjector:
    def __init__(self, params: Params, rng: np.random.Generator, emit: EmitFn) -> None:
        self.params = params
        self.rng = rng
        self._emit = emit
        self.failures: dict[int, int] = {}  # unit -> failure type (only active ones)
        self._handlers: dict[int, FailureHandler] = {}
        self._stuck: dict[int, np.ndarray] = {}
        self._motor_instance = 0

    def register(self, unit: int, handler: FailureHandler) -> None:
        self._handlers[int(unit)] = handler

    @property
    def mavlink_silent(self) -> bool:
        """MAVLINK_SIGNAL OFF: the vehicle sends nothing and ignores input (but INJECT_FAILURE)."""
        return self.failures.get(UNIT_MAVLINK, F_OK) == F_OFF

    def healthy(self, unit: int) -> bool:
        return self.failures.get(unit, F_OK) == F_OK

    def apply(self, unit: int, value: np.ndarray) -> np.ndarray | None:
        """The sensor value the estimator gets (None: no sample)."""
        ft = self.failures.get(unit, F_OK)
        if ft == F_OK:
            self._stuck[unit] = value
            return value
        if ft == F_OFF:
            return None
        if ft == F_STUCK:
            return self._stuck.get(unit, value)
        if ft == F_GARBAGE:
            return self.rng.normal(0.0, 100.0, value.shape)
        return value

    def apply_motors(self, u: np.ndarray) -> np.ndarray:
        """Motor OFF: instance 0 stops all motors, 1..4 that one."""
        if self.failures.get(UNIT_MOTOR, F_OK) == F_OFF:
            inst = self._motor_instance
            if inst == 0:
                u[:] = 0.0
            elif 1 <= inst <= len(u):
                u[inst - 1] = 0.0
        return u

    def inject(self, t: int, p: list[float], counters: dict[str, int]) -> int:
        """MAV_CMD_INJECT_FAILURE param1 unit, param2 type, param3 instance -> MAV_RESULT."""
        if self.params["SYS_FAILURE_EN"] != 1:
            self._emit(t, "Failure injection disabled (SYS_FAILURE_EN)", SEV_WARNING)
            return DENIED
        if not all(math.isfinite(v) for v in p[0:2]):
            counters["invalid_fields"] += 1
            return DENIED
        unit, ftype = int(p[0]), int(p[1])
        inst = p[2] if math.isfinite(p[2]) else 0.0
        handler = self._handlers.get(unit)
        if handler is not None:
            try:
                ok = bool(handler(unit, ftype, inst))
            except Exception as exc:  # a handler bug must not take the autopilot down
                self._emit(t, f"Failure injection unit {unit} failed: {exc}", SEV_CRITICAL)
                return FAILED
            if ok:
                self._emit(t, f"Failure injected: unit {unit} type {ftype}", SEV_WARNING)
            return ACCEPTED if ok else UNSUPPORTED
        if unit not in SUPPORTED or ftype not in SUPPORTED[unit]:
            self._emit(t, f"Failure unit {unit} type {ftype} unsupported", SEV_WARNING)
            return UNSUPPORTED
        if ftype == F_OK:
            self.failures.pop(unit, None)
            self._emit(t, f"Failure cleared: unit {unit}", SEV_INFO)
        else:
            self.failures[unit] = ftype
            if unit == UNIT_MOTOR:
                self._motor_instance = int(inst)
            self._emit(t, f"Failure injected: unit {unit} type {ftype}", SEV_WARNING)
        return ACCEPTED
