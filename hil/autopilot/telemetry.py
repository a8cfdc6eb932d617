"""Telemetry streams: PX4's default rates per link mode and the message builders.

Rates follow PX4's ``src/modules/mavlink/mavlink_main.cpp`` (``configure_streams_to_default``):
MAVLINK_MODE_ONBOARD streams ATTITUDE at 100 Hz, ATTITUDE_QUATERNION 50, GLOBAL_POSITION_INT
50, LOCAL_POSITION_NED 30, ALTITUDE 10, POSITION_TARGET_LOCAL_NED 10, EXTENDED_SYS_STATE 5,
ESTIMATOR_STATUS 1, SYSTEM_TIME 1, HOME_POSITION 0.5, BATTERY_STATUS 0.5; HEARTBEAT is
sent at 1 Hz on every link.  The emulator's onboard default for ATTITUDE is 50 Hz, not
100 (CPU: encoding in Python at 100 Hz costs more than the runner can afford at >= 10x real
time; raise it with ``AutopilotConfig.stream_rates_hz`` or MAV_CMD_SET_MESSAGE_INTERVAL).
MAVLINK_MODE_NORMAL (the GCS link) uses PX4's lower rates.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
from pymavlink.dialects.v20 import common as mavlink
from pymavlink.dialects.v20.common import MAVLink_message

from hil.autopilot.failure import UNIT_ACCEL, UNIT_GYRO, UNIT_MAG
from hil.autopilot.modes import MainMode, encode_custom_mode

if TYPE_CHECKING:
    from hil.autopilot.autopilot import Autopilot

M = mavlink

ONBOARD_RATES_HZ: dict[str, float] = {
    "HEARTBEAT": 1.0,
    "ATTITUDE": 50.0,  # PX4: 100 (see module docstring)
    "ATTITUDE_QUATERNION": 50.0,
    "GLOBAL_POSITION_INT": 50.0,
    "LOCAL_POSITION_NED": 30.0,
    "ALTITUDE": 10.0,
    "POSITION_TARGET_LOCAL_NED": 10.0,
    "EXTENDED_SYS_STATE": 5.0,
    "SYS_STATUS": 5.0,
    "ESTIMATOR_STATUS": 1.0,
    "SYSTEM_TIME": 1.0,
    "HOME_POSITION": 0.5,
    "BATTERY_STATUS": 0.5,
    "GPS_RAW_INT": 5.0,  # PX4: "unlimited" (each GPS update); the position sensor runs at 10 Hz
    "HIGHRES_IMU": 50.0,
    "ODOMETRY": 30.0,
    "ATTITUDE_TARGET": 10.0,
    "VFR_HUD": 10.0,
    "SERVO_OUTPUT_RAW": 10.0,
    "NAV_CONTROLLER_OUTPUT": 10.0,
    "TIMESYNC": 10.0,  # PX4-initiated (tc1 = 0, ts1 = sim time in ns)
    "SCALED_PRESSURE": 1.0,
    "GPS_GLOBAL_ORIGIN": 1.0,
    "PING": 1.0,
}

NORMAL_RATES_HZ: dict[str, float] = {
    "HEARTBEAT": 1.0,
    "ATTITUDE": 15.0,
    "ATTITUDE_QUATERNION": 0.0,
    "GLOBAL_POSITION_INT": 5.0,
    "LOCAL_POSITION_NED": 1.0,
    "ALTITUDE": 1.0,
    "POSITION_TARGET_LOCAL_NED": 1.5,
    "EXTENDED_SYS_STATE": 1.0,
    "SYS_STATUS": 1.0,
    "ESTIMATOR_STATUS": 0.5,
    "SYSTEM_TIME": 1.0,
    "HOME_POSITION": 0.5,
    "BATTERY_STATUS": 0.5,
    "GPS_RAW_INT": 1.0,
    "ATTITUDE_TARGET": 2.0,
    "VFR_HUD": 4.0,
    "SERVO_OUTPUT_RAW": 1.0,
    "NAV_CONTROLLER_OUTPUT": 1.0,
    "GPS_GLOBAL_ORIGIN": 1.0,
    "PING": 0.1,
}

# PX4 SITL raises these on the GCS link (ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink:
# ``mavlink stream -r 50 -s LOCAL_POSITION_NED -u $udp_gcs_port_local`` ...).
SITL_GCS_RATES_HZ: dict[str, float] = {
    "POSITION_TARGET_LOCAL_NED": 50.0,
    "LOCAL_POSITION_NED": 50.0,
    "GLOBAL_POSITION_INT": 50.0,
    "ATTITUDE": 50.0,
    "ATTITUDE_QUATERNION": 50.0,
    "ATTITUDE_TARGET": 50.0,
}

# Fixed epoch for SYSTEM_TIME.time_unix_usec (2026-01-01T00:00:00Z) + sim time: deterministic.
SIM_EPOCH_UNIX_US = 1_767_225_600_000_000
EARTH_RADIUS_M = 6_371_000.0

SENSOR_GYRO = M.MAV_SYS_STATUS_SENSOR_3D_GYRO
SENSOR_ACCEL = M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
SENSOR_MAG = M.MAV_SYS_STATUS_SENSOR_3D_MAG
SENSOR_BARO = M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
SENSOR_GPS = M.MAV_SYS_STATUS_SENSOR_GPS
CONTROL_BITS = (
    M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
)
SENSOR_AHRS = M.MAV_SYS_STATUS_AHRS
SENSOR_PREARM = M.MAV_SYS_STATUS_PREARM_CHECK

PX4_VERSION = (1 << 24) | (14 << 16) | (0 << 8) | 255  # "v1.14.0", FIRMWARE_VERSION_TYPE_OFFICIAL


def ned_to_geodetic(n: float, e: float, d: float, lat0: float, lon0: float, alt0: float) -> tuple[float, float, float]:
    """Local NED -> (lat deg, lon deg, alt AMSL m), equirectangular about the home point.

    PX4 uses an azimuthal-equidistant projection; for the few hundred metres a flight
    covers the two agree to well below a millimetre.
    """
    lat = lat0 + math.degrees(n / EARTH_RADIUS_M)
    lon = lon0 + math.degrees(e / (EARTH_RADIUS_M * math.cos(math.radians(lat0))))
    return lat, lon, alt0 - d


def geodetic_to_ne(lat: float, lon: float, lat0: float, lon0: float) -> tuple[float, float]:
    """(lat, lon) deg -> local (north, east) m about the home point; inverse of ned_to_geodetic."""
    n = math.radians(lat - lat0) * EARTH_RADIUS_M
    e = math.radians(lon - lon0) * EARTH_RADIUS_M * math.cos(math.radians(lat0))
    return n, e


def pressure_hpa(alt_amsl_m: float) -> float:
    """ISA static pressure at an altitude (the inverse of PX4's baro altitude formula)."""
    return 1013.25 * max(0.0, 1.0 - 2.25577e-5 * alt_amsl_m) ** 5.25588


def rot_to_quat_wxyz(R: np.ndarray) -> list[float]:
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        w, x, y, z = 0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2
        w, x, y, z = (R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s
    elif R[1, 1] > R[2, 2]:
        s = math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2
        w, x, y, z = (R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s
    else:
        s = math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2
        w, x, y, z = (R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    return [float(w), float(x), float(y), float(z)]


def param_wire_value(value: float, param_type: int) -> float:
    """PX4's byte-wise parameter encoding: an INT32's bits are sent in the float field."""
    if param_type == M.MAV_PARAM_TYPE_INT32:
        return float(struct.unpack("<f", struct.pack("<i", int(value)))[0])
    return float(value)


def param_from_wire(wire: float, param_type: int) -> float:
    if param_type == M.MAV_PARAM_TYPE_INT32:
        return float(struct.unpack("<i", struct.pack("<f", wire))[0])
    return float(wire)


# ---------------------------------------------------------------------------------------
# builders: each takes the autopilot and returns one message for the current sim time
# ---------------------------------------------------------------------------------------


def heartbeat(ap: Autopilot) -> MAVLink_message:
    """PX4 streams/HEARTBEAT.hpp: base_mode from the vehicle_control_mode flags (manual ->
    MANUAL_INPUT, attitude -> STABILIZE, auto -> AUTO | GUIDED | STABILIZE): armed OFFBOARD
    with position/velocity/attitude setpoints is 145, with body rates 129; armed AUTO 157."""
    cm = ap.commander
    main = (encode_custom_mode(cm.mode) >> 16) & 0xFF
    base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if cm.armed:
        base |= M.MAV_MODE_FLAG_SAFETY_ARMED
    if main in (MainMode.POSCTL, MainMode.ALTCTL, MainMode.STABILIZED, MainMode.MANUAL):
        base |= M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
    elif main == MainMode.ACRO:
        base |= M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    elif main == MainMode.AUTO:
        base |= M.MAV_MODE_FLAG_AUTO_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
    elif main == MainMode.OFFBOARD and ap.offboard_kind != "rates":
        base |= M.MAV_MODE_FLAG_STABILIZE_ENABLED
    if cm.terminated:
        status = M.MAV_STATE_FLIGHT_TERMINATION
    elif cm.failsafe and cm.armed:
        status = M.MAV_STATE_CRITICAL
    elif cm.armed:
        status = M.MAV_STATE_ACTIVE
    elif ap.time_ns < 1_000_000_000:
        status = M.MAV_STATE_BOOT
    else:
        status = M.MAV_STATE_STANDBY
    return M.MAVLink_heartbeat_message(
        M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base, encode_custom_mode(cm.mode), status, 3
    )


def attitude(ap: Autopilot) -> MAVLink_message:
    e = ap.estimate
    r = e.rates_frd
    return M.MAVLink_attitude_message(ap.time_boot_ms, e.roll, e.pitch, e.yaw, float(r[0]), float(r[1]), float(r[2]))


def attitude_quaternion(ap: Autopilot) -> MAVLink_message:
    e = ap.estimate
    q = rot_to_quat_wxyz(e.R)
    r = e.rates_frd
    return M.MAVLink_attitude_quaternion_message(
        ap.time_boot_ms, q[0], q[1], q[2], q[3], float(r[0]), float(r[1]), float(r[2]), [0.0, 0.0, 0.0, 0.0]
    )


def local_position_ned(ap: Autopilot) -> MAVLink_message:
    p, v = ap.estimate.position_ned, ap.estimate.velocity_ned
    return M.MAVLink_local_position_ned_message(
        ap.time_boot_ms, float(p[0]), float(p[1]), float(p[2]), float(v[0]), float(v[1]), float(v[2])
    )


def global_position_int(ap: Autopilot) -> MAVLink_message:
    p, v = ap.estimate.position_ned, ap.estimate.velocity_ned
    c = ap.cfg
    lat, lon, alt = ned_to_geodetic(float(p[0]), float(p[1]), float(p[2]), c.home_lat_deg, c.home_lon_deg, c.home_alt_m)
    rel = ap.home_ned[2] - float(p[2])
    hdg = int(round(math.degrees(ap.estimate.yaw) % 360.0 * 100)) % 36000
    return M.MAVLink_global_position_int_message(
        ap.time_boot_ms,
        int(round(lat * 1e7)),
        int(round(lon * 1e7)),
        int(round(alt * 1000)),
        int(round(rel * 1000)),
        _i16(v[0] * 100),
        _i16(v[1] * 100),
        _i16(v[2] * 100),
        hdg,
    )


def altitude(ap: Autopilot) -> MAVLink_message:
    d = float(ap.estimate.position_ned[2])
    amsl = ap.cfg.home_alt_m - d
    return M.MAVLink_altitude_message(
        ap.time_ns // 1000, amsl, amsl, -d, ap.home_ned[2] - d, math.nan, math.nan
    )


def extended_sys_state(ap: Autopilot) -> MAVLink_message:
    """PX4 streams/EXTENDED_SYS_STATE.hpp: TAKEOFF / LANDING from the navigator's current
    setpoint type (so RTL's final descent is LANDING too)."""
    if ap.landed:
        ls = M.MAV_LANDED_STATE_ON_GROUND
    elif ap.sp_type == "takeoff":
        ls = M.MAV_LANDED_STATE_TAKEOFF
    elif ap.sp_type == "land":
        ls = M.MAV_LANDED_STATE_LANDING
    else:
        ls = M.MAV_LANDED_STATE_IN_AIR
    return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, ls)


def sys_status(ap: Autopilot) -> MAVLink_message:
    t = ap.time_ns
    est = ap.est
    present = SENSOR_GYRO | SENSOR_ACCEL | SENSOR_MAG | SENSOR_BARO | SENSOR_GPS | CONTROL_BITS | SENSOR_AHRS | SENSOR_PREARM
    enabled = present
    health = CONTROL_BITS
    if est.imu_ok(t) and ap.failure.healthy(UNIT_GYRO):
        health |= SENSOR_GYRO
    if est.imu_ok(t) and ap.failure.healthy(UNIT_ACCEL):
        health |= SENSOR_ACCEL
    if ap.failure.healthy(UNIT_MAG):
        health |= SENSOR_MAG
    if est.baro_ok(t):
        health |= SENSOR_BARO
    if est.gps_ok(t):
        health |= SENSOR_GPS
    if est.converged(t):
        health |= SENSOR_AHRS
    if ap.commander.preflight_failure(ap.health) is None:
        health |= SENSOR_PREARM
    c = ap.counters
    return M.MAVLink_sys_status_message(
        present, enabled, health, 0, 16800, -1, 100, 0,
        min(65535, c["bad_crc"] + c["bad_data"]), 0, 0, 0, 0,
    )


def estimator_status(ap: Autopilot) -> MAVLink_message:
    t = ap.time_ns
    est = ap.est
    flags = 0
    if est.attitude_ok(t):
        flags |= M.ESTIMATOR_ATTITUDE
    if est.velocity_valid(t):
        flags |= M.ESTIMATOR_VELOCITY_HORIZ | M.ESTIMATOR_VELOCITY_VERT
    if est.local_position_valid(t):
        flags |= M.ESTIMATOR_POS_HORIZ_REL | M.ESTIMATOR_POS_HORIZ_ABS | M.ESTIMATOR_PRED_POS_HORIZ_REL | M.ESTIMATOR_PRED_POS_HORIZ_ABS
    if est.altitude_valid(t):
        flags |= M.ESTIMATOR_POS_VERT_ABS
    if not est.gps_ok(t):
        flags |= M.ESTIMATOR_GPS_GLITCH
    var = est.variances()
    return M.MAVLink_estimator_status_message(
        t // 1000, flags, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
        float(math.sqrt(max(var[0], var[1]))), float(math.sqrt(var[2])),
    )


def system_time(ap: Autopilot) -> MAVLink_message:
    return M.MAVLink_system_time_message(SIM_EPOCH_UNIX_US + ap.time_ns // 1000, ap.time_boot_ms)


def home_position(ap: Autopilot) -> MAVLink_message:
    c = ap.cfg
    n, e, d = ap.home_ned
    lat, lon, alt = ned_to_geodetic(n, e, d, c.home_lat_deg, c.home_lon_deg, c.home_alt_m)
    return M.MAVLink_home_position_message(
        int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
        n, e, d, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, ap.time_ns // 1000,
    )


def battery_status(ap: Autopilot) -> MAVLink_message:
    # No battery model: a full 4S pack, reported as such (documented).
    cells = [4200, 4200, 4200, 4200] + [65535] * 6
    return M.MAVLink_battery_status_message(
        0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 32767, cells, -1, -1, -1, 100
    )


def position_target_local_ned(ap: Autopilot) -> MAVLink_message:
    pc = ap.pos_ctl
    p, v, a = pc.pos_sp, pc.vel_sp, pc.acc_sp
    mask = 0
    for i, bit in enumerate((1, 2, 4)):
        if not math.isfinite(float(p[i])):
            mask |= bit
    for i, bit in enumerate((8, 16, 32)):
        if not math.isfinite(float(v[i])):
            mask |= bit
    return M.MAVLink_position_target_local_ned_message(
        ap.time_boot_ms, M.MAV_FRAME_LOCAL_NED, mask,
        float(p[0]), float(p[1]), float(p[2]), float(v[0]), float(v[1]), float(v[2]),
        float(a[0]), float(a[1]), float(a[2]), float(ap.yaw_sp), 0.0,
    )


def gps_raw_int(ap: Autopilot) -> MAVLink_message:
    """The position sensor as a GPS receiver (fix, accuracy) at the estimate's position."""
    ok = ap.est.gps_ok(ap.time_ns)
    p = ap.estimate.position_ned
    c = ap.cfg
    lat, lon, alt = ned_to_geodetic(float(p[0]), float(p[1]), float(p[2]), c.home_lat_deg, c.home_lon_deg, c.home_alt_m)
    v = ap.estimate.velocity_ned
    vel = math.hypot(float(v[0]), float(v[1]))
    cog = int(round(math.degrees(math.atan2(float(v[1]), float(v[0]))) % 360.0 * 100)) % 36000
    return M.MAVLink_gps_raw_int_message(
        ap.time_ns // 1000,
        M.GPS_FIX_TYPE_3D_FIX if ok else M.GPS_FIX_TYPE_NO_FIX,
        int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
        50 if ok else 65535, 80 if ok else 65535,
        min(65534, int(round(vel * 100))), cog if vel > 0.05 else 65535,
        12 if ok else 0,
    )


def highres_imu(ap: Autopilot) -> MAVLink_message:
    acc, gyr = ap.imu_frd if ap.imu_frd is not None else (np.zeros(3), np.zeros(3))
    alt = ap.cfg.home_alt_m + ap.baro_alt_m
    mag = ap.estimate.R.T @ np.array([0.2, 0.0, 0.4])  # no magnetometer: a nominal field, from the attitude
    return M.MAVLink_highres_imu_message(
        ap.time_ns // 1000, float(acc[0]), float(acc[1]), float(acc[2]), float(gyr[0]), float(gyr[1]), float(gyr[2]),
        float(mag[0]), float(mag[1]), float(mag[2]),
        pressure_hpa(alt), 0.0, alt, 25.0, 0x1BFF, 0,
    )


def odometry(ap: Autopilot) -> MAVLink_message:
    """PX4 streams/ODOMETRY.hpp: pose in LOCAL_NED, velocity and rates in BODY_FRD."""
    e = ap.estimate
    p = e.position_ned
    v = e.R.T @ e.velocity_ned
    r = e.rates_frd
    cov = [math.nan] + [0.0] * 20
    return M.MAVLink_odometry_message(
        ap.time_ns // 1000, M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_FRD, float(p[0]), float(p[1]), float(p[2]),
        rot_to_quat_wxyz(e.R), float(v[0]), float(v[1]), float(v[2]), float(r[0]), float(r[1]), float(r[2]),
        cov, cov, 0, M.MAV_ESTIMATOR_TYPE_AUTOPILOT, 0,
    )


def attitude_target(ap: Autopilot) -> MAVLink_message:
    att = ap.offboard_att if ap.mode == "OFFBOARD" and ap.offboard_kind == "attitude" else ap.att_sp
    R = att.R if att is not None else ap.estimate.R
    r = ap.rates_sp
    return M.MAVLink_attitude_target_message(
        ap.time_boot_ms, 0, rot_to_quat_wxyz(R), float(r[0]), float(r[1]), float(r[2]), float(ap.thrust)
    )


def vfr_hud(ap: Autopilot) -> MAVLink_message:
    e = ap.estimate
    v = e.velocity_ned
    gs = math.hypot(float(v[0]), float(v[1]))
    hdg = int(round(math.degrees(e.yaw) % 360.0)) % 360
    return M.MAVLink_vfr_hud_message(
        gs, gs, hdg, int(max(0.0, min(100.0, ap.thrust * 100.0))), ap.cfg.home_alt_m - float(e.position_ned[2]),
        -float(v[2]),
    )


def servo_output_raw(ap: Autopilot) -> MAVLink_message:
    pwm = [int(round(1000 + 1000 * float(u))) if ap.armed else 900 for u in ap.motor_cmd[:4]]
    pwm += [0] * (8 - len(pwm))
    return M.MAVLink_servo_output_raw_message((ap.time_ns // 1000) & 0xFFFFFFFF, 0, *pwm)


def nav_controller_output(ap: Autopilot) -> MAVLink_message:
    e = ap.estimate
    sp = ap.pos_ctl.pos_sp
    d = sp[0:2] - e.position_ned[0:2]
    dist = float(math.hypot(float(d[0]), float(d[1]))) if np.all(np.isfinite(d)) else 0.0
    bearing = math.degrees(math.atan2(float(d[1]), float(d[0]))) if dist > 0 else 0.0
    alt_err = float(e.position_ned[2] - sp[2]) if math.isfinite(float(sp[2])) else 0.0
    att = ap.att_sp
    roll = pitch = 0.0
    if att is not None:
        R = att.R
        pitch = math.degrees(-math.asin(max(-1.0, min(1.0, float(R[2, 0])))))
        roll = math.degrees(math.atan2(float(R[2, 1]), float(R[2, 2])))
    return M.MAVLink_nav_controller_output_message(
        roll, pitch, _i16(math.degrees(ap.yaw_sp)), _i16(bearing), min(65535, int(dist)), alt_err, 0.0, 0.0
    )


def timesync(ap: Autopilot) -> MAVLink_message:
    return M.MAVLink_timesync_message(0, ap.time_ns)  # PX4-initiated: the peer answers with tc1


def scaled_pressure(ap: Autopilot) -> MAVLink_message:
    return M.MAVLink_scaled_pressure_message(
        ap.time_boot_ms, pressure_hpa(ap.cfg.home_alt_m + ap.baro_alt_m), 0.0, 2500, 0
    )


def gps_global_origin(ap: Autopilot) -> MAVLink_message:
    c = ap.cfg
    return M.MAVLink_gps_global_origin_message(
        int(round(c.home_lat_deg * 1e7)), int(round(c.home_lon_deg * 1e7)), int(round(c.home_alt_m * 1000)),
        ap.time_ns // 1000,
    )


def ping(ap: Autopilot) -> MAVLink_message:
    return M.MAVLink_ping_message(ap.time_ns // 1000, (ap.time_ns // 1_000_000_000) & 0xFFFFFFFF, 0, 0)


def autopilot_version(ap: Autopilot) -> MAVLink_message:
    """Capabilities: what the emulator implements of what PX4 sets (mavlink_main.cpp,
    ``Mavlink::send_autopilot_capabilities``); PX4's MISSION_* bits are left out: no missions."""
    caps = (
        M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
        | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
        | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
        | M.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
    )
    return M.MAVLink_autopilot_version_message(
        caps, PX4_VERSION, PX4_VERSION, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, ap.cfg.system_id
    )


class ProtocolVersionMessage(MAVLink_message):
    """PROTOCOL_VERSION (id 300), which pymavlink's common dialect lacks (it is in
    minimal.xml): version, min_version, max_version uint16, spec/library hash uint8[8]."""

    id = 300
    msgname = "PROTOCOL_VERSION"
    fieldnames = ["version", "min_version", "max_version", "spec_version_hash", "library_version_hash"]
    ordered_fieldnames = fieldnames
    fieldtypes = ["uint16_t", "uint16_t", "uint16_t", "uint8_t", "uint8_t"]
    fielddisplays_by_name: dict[str, str] = {}
    fieldenums_by_name: dict[str, str] = {}
    fieldunits_by_name: dict[str, str] = {}
    native_format = bytearray(b"<HHHBB")
    orders = [0, 1, 2, 3, 4]
    lengths = [1, 1, 1, 8, 8]
    array_lengths = [0, 0, 0, 8, 8]
    crc_extra = 217
    unpacker = struct.Struct("<HHH8B8B")
    instance_field = None
    instance_offset = -1

    def __init__(self, version: int, min_version: int, max_version: int) -> None:
        MAVLink_message.__init__(self, ProtocolVersionMessage.id, ProtocolVersionMessage.msgname)
        self._fieldnames = ProtocolVersionMessage.fieldnames
        self._instance_field = None
        self._instance_offset = -1
        self.version = version
        self.min_version = min_version
        self.max_version = max_version
        self.spec_version_hash = [0] * 8
        self.library_version_hash = [0] * 8

    def pack(self, mav: mavlink.MAVLink, force_mavlink1: bool = False) -> bytes:
        return self._pack(mav, self.crc_extra, self.unpacker.pack(
            self.version, self.min_version, self.max_version, *self.spec_version_hash, *self.library_version_hash),
            force_mavlink1=force_mavlink1)


def protocol_version(ap: Autopilot, link_mavlink2: bool) -> MAVLink_message:
    """PX4 Mavlink::send_protocol_version: version = current protocol x 100, 100..200."""
    return ProtocolVersionMessage(200 if link_mavlink2 else 100, 100, 200)


def _i16(v: float) -> int:
    if not math.isfinite(v):
        return 0
    return int(max(-32768, min(32767, round(v))))


BUILDERS: dict[str, Callable[[Autopilot], MAVLink_message]] = {
    "HEARTBEAT": heartbeat,
    "ATTITUDE": attitude,
    "ATTITUDE_QUATERNION": attitude_quaternion,
    "LOCAL_POSITION_NED": local_position_ned,
    "GLOBAL_POSITION_INT": global_position_int,
    "ALTITUDE": altitude,
    "EXTENDED_SYS_STATE": extended_sys_state,
    "SYS_STATUS": sys_status,
    "ESTIMATOR_STATUS": estimator_status,
    "SYSTEM_TIME": system_time,
    "HOME_POSITION": home_position,
    "BATTERY_STATUS": battery_status,
    "POSITION_TARGET_LOCAL_NED": position_target_local_ned,
    "GPS_RAW_INT": gps_raw_int,
    "AUTOPILOT_VERSION": autopilot_version,
    "HIGHRES_IMU": highres_imu,
    "ODOMETRY": odometry,
    "ATTITUDE_TARGET": attitude_target,
    "VFR_HUD": vfr_hud,
    "SERVO_OUTPUT_RAW": servo_output_raw,
    "NAV_CONTROLLER_OUTPUT": nav_controller_output,
    "TIMESYNC": timesync,
    "SCALED_PRESSURE": scaled_pressure,
    "GPS_GLOBAL_ORIGIN": gps_global_origin,
    "PING": ping,
}

# SET_MESSAGE_INTERVAL: every stream but HEARTBEAT (PX4 set_message_interval refuses it).
STREAMABLE: frozenset[str] = frozenset(BUILDERS) - {"HEARTBEAT"}

# message id -> name, for SET_MESSAGE_INTERVAL / REQUEST_MESSAGE
ID_TO_NAME: dict[int, str] = {getattr(M, f"MAVLINK_MSG_ID_{name}"): name for name in BUILDERS}


class StreamSchedule:
    """Per-link stream intervals in sim nanoseconds and the next due time of each."""

    def __init__(self, rates_hz: dict[str, float]) -> None:
        self.default_rates = dict(rates_hz)
        self.interval_ns: dict[str, int] = {}
        self.next_ns: dict[str, int] = {}
        for name, hz in rates_hz.items():
            self.set_rate(name, hz, 0)

    def set_rate(self, name: str, hz: float, now_ns: int) -> None:
        if hz <= 0:
            self.interval_ns.pop(name, None)
            self.next_ns.pop(name, None)
            return
        self.interval_ns[name] = max(1, int(round(1e9 / hz)))
        self.next_ns[name] = now_ns

    def set_interval_us(self, name: str, interval_us: float, now_ns: int) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL semantics: -1 off, 0 default, > 0 microseconds."""
        if interval_us < 0:
            self.set_rate(name, 0.0, now_ns)
        elif interval_us == 0:
            self.set_rate(name, self.default_rates.get(name, 0.0), now_ns)
        else:
            self.set_rate(name, 1e6 / interval_us, now_ns)

    def due(self, now_ns: int) -> list[str]:
        out = []
        for name, t in self.next_ns.items():
            if now_ns >= t:
                out.append(name)
                iv = self.interval_ns[name]
                nt = t + iv
                self.next_ns[name] = nt if nt > now_ns else now_ns + iv
        return out
