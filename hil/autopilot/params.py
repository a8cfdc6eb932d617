"""PX4 parameters the emulator uses: PX4's names, types, defaults and ranges.

Defaults are PX4's (v1.14 parameter reference) except where a comment says otherwise.
Gains keep PX4's meaning: the rate controller outputs a torque normalised to the
airframe's largest achievable torque about that axis, as PX4's control allocator does.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from hil.autopilot.errors import ParamError

INT32 = mavlink.MAV_PARAM_TYPE_INT32
REAL32 = mavlink.MAV_PARAM_TYPE_REAL32


@dataclass(frozen=True)
class ParamSpec:
    name: str
    type: int  # MAV_PARAM_TYPE_INT32 or MAV_PARAM_TYPE_REAL32
    default: float
    min: float
    max: float
    description: str


def _f(name: str, default: float, lo: float, hi: float, desc: str) -> ParamSpec:
    return ParamSpec(name, REAL32, default, lo, hi, desc)


def _i(name: str, default: int, lo: int, hi: int, desc: str) -> ParamSpec:
    return ParamSpec(name, INT32, float(default), float(lo), float(hi), desc)


SPECS: tuple[ParamSpec, ...] = (
    _f("COM_OF_LOSS_T", 1.0, 0.0, 60.0, "offboard loss timeout (s)"),
    _i("COM_OBL_RC_ACT", 0, 0, 7, "offboard loss action: 0 Position, 1 Altitude, 2 Manual, 3 Return, 4 Land, 5 Hold, 6 Terminate, 7 Disarm"),
    _f("COM_DISARM_LAND", 2.0, -1.0, 20.0, "auto-disarm this long after landing (s), <0 off"),
    _f("COM_DISARM_PRFLT", 10.0, -1.0, 20.0, "auto-disarm when armed but not taken off (s), <0 off"),
    _i("COM_ARM_CHK_ESCS", 0, 0, 1, "unused by the emulator (present for tools that read it)"),
    _f("MPC_XY_VEL_MAX", 12.0, 0.0, 20.0, "maximum horizontal velocity (m/s)"),
    _f("MPC_Z_VEL_MAX_UP", 3.0, 0.5, 8.0, "maximum ascent velocity (m/s)"),
    _f("MPC_Z_VEL_MAX_DN", 1.5, 0.5, 4.0, "maximum descent velocity (m/s)"),
    _f("MPC_TKO_SPEED", 1.5, 1.0, 5.0, "take-off climb rate (m/s)"),
    _f("MPC_LAND_SPEED", 0.7, 0.6, 4.0, "landing descent rate (m/s)"),
    _f("MPC_TILTMAX_AIR", 45.0, 20.0, 89.0, "maximum tilt in the air (deg)"),
    _f("MPC_XY_P", 0.95, 0.0, 2.0, "horizontal position gain (1/s)"),
    _f("MPC_Z_P", 1.0, 0.1, 1.5, "vertical position gain (1/s)"),
    _f("MPC_XY_VEL_P_ACC", 1.8, 1.2, 5.0, "horizontal velocity P gain (m/s^2 per m/s)"),
    _f("MPC_XY_VEL_I_ACC", 0.4, 0.0, 60.0, "horizontal velocity I gain"),
    _f("MPC_XY_VEL_D_ACC", 0.2, 0.1, 2.0, "horizontal velocity D gain"),
    _f("MPC_Z_VEL_P_ACC", 4.0, 2.0, 15.0, "vertical velocity P gain"),
    _f("MPC_Z_VEL_I_ACC", 2.0, 0.2, 3.0, "vertical velocity I gain"),
    _f("MPC_Z_VEL_D_ACC", 0.0, 0.0, 2.0, "vertical velocity D gain"),
    _f("MPC_THR_MIN", 0.12, 0.05, 0.5, "minimum collective thrust in the air (normalised)"),
    _f("MPC_THR_MAX", 1.0, 0.0, 1.0, "maximum collective thrust (normalised)"),
    _f("MPC_YAWRAUTO_MAX", 45.0, 5.0, 360.0, "maximum yaw rate in auto/offboard modes (deg/s)"),
    _f("MPC_ACC_HOR", 3.0, 2.0, 15.0, "maximum horizontal acceleration (m/s^2)"),
    _f("MC_ROLL_P", 6.5, 0.0, 12.0, "roll attitude gain (1/s)"),
    _f("MC_PITCH_P", 6.5, 0.0, 12.0, "pitch attitude gain (1/s)"),
    _f("MC_YAW_P", 2.8, 0.0, 5.0, "yaw attitude gain (1/s)"),
    _f("MC_ROLLRATE_P", 0.15, 0.01, 0.5, "roll rate P gain (normalised torque per rad/s)"),
    _f("MC_ROLLRATE_I", 0.2, 0.0, 10.0, "roll rate I gain"),
    _f("MC_ROLLRATE_D", 0.003, 0.0, 0.01, "roll rate D gain"),
    _f("MC_PITCHRATE_P", 0.15, 0.01, 0.6, "pitch rate P gain"),
    _f("MC_PITCHRATE_I", 0.2, 0.0, 10.0, "pitch rate I gain"),
    _f("MC_PITCHRATE_D", 0.003, 0.0, 0.01, "pitch rate D gain"),
    _f("MC_YAWRATE_P", 0.2, 0.0, 0.6, "yaw rate P gain"),
    _f("MC_YAWRATE_I", 0.1, 0.0, 10.0, "yaw rate I gain"),
    _f("MC_YAWRATE_D", 0.0, 0.0, 0.01, "yaw rate D gain"),
    _f("MC_ROLLRATE_MAX", 220.0, 0.0, 1800.0, "maximum roll rate (deg/s)"),
    _f("MC_PITCHRATE_MAX", 220.0, 0.0, 1800.0, "maximum pitch rate (deg/s)"),
    _f("MC_YAWRATE_MAX", 200.0, 0.0, 1800.0, "maximum yaw rate (deg/s)"),
    _f("MIS_TAKEOFF_ALT", 2.5, 0.0, 80.0, "take-off altitude above home (m)"),
    _f("RTL_RETURN_ALT", 60.0, 0.0, 150.0, "return altitude above home (m)"),
    _f("NAV_ACC_RAD", 10.0, 0.05, 200.0, "acceptance radius (m); RTL's return-altitude rule uses it"),
    _f("RTL_DESCEND_ALT", 30.0, 2.0, 100.0, "altitude above home to descend to before landing (m; not acted on)"),
    _f("RTL_MIN_DIST", 10.0, 0.5, 100.0, "radius around home where the cone rule sets the return altitude (m)"),
    _i("RTL_CONE_ANG", 45, 0, 90, "half-angle of the return altitude cone (deg); 0: always RTL_RETURN_ALT"),
    _f("LNDMC_Z_VEL_MAX", 0.5, 0.0, 2.0, "land detector: maximum vertical speed (m/s)"),
    _f("LNDMC_XY_VEL_MAX", 1.5, 0.0, 5.0, "land detector: maximum horizontal speed (m/s)"),
    _f("LNDMC_TRIG_TIME", 1.0, 0.1, 10.0, "land detector: time the conditions must hold (s)"),
    _i("SYS_FAILURE_EN", 0, 0, 1, "enable MAV_CMD_INJECT_FAILURE"),
    _i("MAV_SYS_ID", 1, 1, 250, "MAVLink system id (read at start)"),
    _i("MAV_COMP_ID", 1, 1, 250, "MAVLink component id (read at start)"),
    # Read by MAVSDK / QGroundControl / MAVROS on connect; present with PX4 SITL's values,
    # not acted on by the emulator.
    _i("SYS_HITL", 0, -1, 2, "HITL mode (not acted on)"),
    _i("SYS_AUTOSTART", 10015, 0, 9999999, "airframe id (SITL quadrotor; not acted on)"),
    _i("MAV_TYPE", 2, 0, 22, "MAV_TYPE (2: quadrotor; not acted on)"),
    _i("MAV_PROTO_VER", 0, 0, 2, "0: MAVLink 1 until the peer speaks 2 (the emulator's behaviour)"),
    _i("SYS_HAS_MAG", 1, 0, 4, "magnetometers (the emulator's heading sensor stands in)"),
    _i("COM_RC_IN_MODE", 3, 0, 4, "manual control input source (no RC is modelled)"),
    _f("COM_RC_LOSS_T", 0.5, 0.0, 35.0, "RC loss timeout (s; no RC is modelled)"),
    _i("COM_DL_LOSS_T", 10, 5, 300, "data-link loss timeout (s; not reproduced)"),
    _i("NAV_DLL_ACT", 0, 0, 6, "data-link loss action (not reproduced)"),
    _i("NAV_RCL_ACT", 2, 0, 6, "RC loss action (not reproduced)"),
    _i("COM_ARM_WO_GPS", 1, 0, 2, "arming without GPS (not acted on: the emulator needs a position)"),
    _i("GF_ACTION", 2, 0, 5, "geofence action (no geofence)"),
    _f("MPC_XY_CRUISE", 5.0, 3.0, 20.0, "horizontal cruise speed in auto modes (m/s; not acted on)"),
    _f("MPC_LAND_ALT1", 10.0, 0.0, 122.0, "altitude to start slowing the descent (m; not acted on)"),
    _f("MPC_LAND_ALT2", 5.0, 0.0, 122.0, "altitude of MPC_LAND_SPEED (m; not acted on)"),
    _f("RTL_LAND_DELAY", 0.0, -1.0, 300.0, "RTL loiter before landing (s; not acted on)"),
)

SPEC_BY_NAME: dict[str, ParamSpec] = {s.name: s for s in SPECS}


class Params(Mapping[str, float]):
    """The parameter store: PX4 names, typed and range-checked values."""

    def __init__(self, overrides: Mapping[str, float] | None = None) -> None:
        self._values: dict[str, float] = {s.name: s.default for s in SPECS}
        self.version = 0  # bumped on every change so controllers can cache
        for name, value in (overrides or {}).items():
            self.set(name, value)

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._values)

    def __len__(self) -> int:
        return len(self._values)

    def index(self, name: str) -> int:
        return list(self._values).index(name)

    def name_at(self, index: int) -> str:
        names = list(self._values)
        if not 0 <= index < len(names):
            raise ParamError(f"parameter index {index} out of range 0..{len(names) - 1}")
        return names[index]

    def set(self, name: str, value: float, param_type: int | None = None, check_range: bool = True) -> float:
        """Set ``name``; raise ParamError (naming what was wrong) on a wrong name, type or range.

        ``check_range=False`` is PARAM_SET over MAVLink: PX4's ``param_set`` does not enforce
        the documented range (values must still be finite, INT32 ones integral)."""
        spec = SPEC_BY_NAME.get(name)
        if spec is None:
            raise ParamError(f"unknown parameter {name!r}")
        if param_type is not None and param_type != spec.type:
            raise ParamError(
                f"parameter {name}: type {param_type} given, expected "
                f"{'INT32' if spec.type == INT32 else 'REAL32'} ({spec.type})"
            )
        v = float(value)
        if not math.isfinite(v):
            raise ParamError(f"parameter {name}: value {value!r} is not finite")
        if spec.type == INT32 and v != int(v):
            raise ParamError(f"parameter {name}: value {value!r} is not an integer")
        if check_range and not spec.min <= v <= spec.max:
            raise ParamError(f"parameter {name}: value {v} out of range [{spec.min}, {spec.max}]")
        self._values[name] = v
        self.version += 1
        return v
