"""MAVLink behaviour against a real UDP client, in lockstep (sim-time waits)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from hil.autopilot.modes import encode_custom_mode
from hil.autopilot.telemetry import param_wire_value

# The make_ap fixture (conftest.py): factory(seed=..., key=..., **config) -> (Autopilot, LockstepClient).
Factory = Any

M = mavlink
ARM = M.MAV_CMD_COMPONENT_ARM_DISARM
VEL_ONLY = 0b0000_1101_1100_0111


def _count(client, name: str) -> int:
    return sum(1 for m in client.received if m.get_type() == name)


def test_heartbeat_and_onboard_rates(make_ap: Factory) -> None:
    ap, c = make_ap()
    assert ap.links["offboard"].local_port > 0
    c.step(250)  # one second
    hb = c.last["HEARTBEAT"]
    assert (hb.type, hb.autopilot) == (M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4)
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.custom_mode == encode_custom_mode("AUTO.LOITER")
    c.received.clear()
    c.step(250)
    assert _count(c, "HEARTBEAT") == 1
    assert 29 <= _count(c, "LOCAL_POSITION_NED") <= 31
    assert 49 <= _count(c, "ATTITUDE_QUATERNION") <= 51
    lp = c.last["LOCAL_POSITION_NED"]
    assert lp.time_boot_ms <= ap.time_boot_ms and ap.time_boot_ms - lp.time_boot_ms < 40
    for name in ("GLOBAL_POSITION_INT", "ALTITUDE", "EXTENDED_SYS_STATE", "SYS_STATUS", "SYSTEM_TIME", "GPS_RAW_INT",
                 "ESTIMATOR_STATUS", "POSITION_TARGET_LOCAL_NED"):
        assert name in c.last, name
    assert c.last["EXTENDED_SYS_STATE"].landed_state == M.MAV_LANDED_STATE_ON_GROUND
    gp = c.last["GLOBAL_POSITION_INT"]
    assert abs(gp.lat / 1e7 - ap.cfg.home_lat_deg) < 1e-5


def test_message_interval_request_message_timesync(make_ap: Factory) -> None:
    ap, c = make_ap()
    assert c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 100_000) == M.MAV_RESULT_ACCEPTED
    assert c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, -1) == M.MAV_RESULT_ACCEPTED
    c.received.clear()
    c.step(250)
    assert 9 <= _count(c, "LOCAL_POSITION_NED") <= 11
    assert _count(c, "ATTITUDE") == 0
    assert c.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == M.MAV_RESULT_ACCEPTED
    av = c.last["AUTOPILOT_VERSION"]
    assert av.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert av.capabilities & M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    assert c.command(M.MAV_CMD_REQUEST_MESSAGE, 99_999) == M.MAV_RESULT_DENIED  # PX4: no such stream
    c.send(M.MAVLink_timesync_message(0, 12345))
    c.service()
    ts = c.last["TIMESYNC"]
    assert ts.ts1 == 12345 and ts.tc1 == ap.time_ns


def test_unsupported_and_other_target(make_ap: Factory) -> None:
    ap, c = make_ap()
    assert c.command(M.MAV_CMD_DO_SET_SERVO, 1, 1500) == M.MAV_RESULT_UNSUPPORTED
    assert ap.counters["unsupported_commands"] == 1
    c.step(250 * 3)
    assert c.command(ARM, 1, target=(42, 1)) == M.MAV_RESULT_FAILED  # PX4 evaluate_target_ok: alien
    assert ap.counters["other_target"] == 1 and not ap.armed


def test_param_protocol(make_ap: Factory) -> None:
    ap, c = make_ap()
    c.send(M.MAVLink_param_request_list_message(1, 1))
    c.service()
    values = [m for m in c.received if m.get_type() == "PARAM_VALUE"]
    assert values[0].param_id == "_HASH_CHECK" and values[0].param_index == 0xFFFF  # PX4 sends the hash first (-1)
    values = values[1:]
    assert len(values) == len(ap.params) == values[0].param_count
    assert sorted(v.param_index for v in values) == list(range(len(ap.params)))
    c.send(M.MAVLink_param_request_read_message(1, 1, b"MPC_TKO_SPEED", -1))
    c.service()
    assert c.last["PARAM_VALUE"].param_id == "MPC_TKO_SPEED" and c.last["PARAM_VALUE"].param_value == 1.5
    # float set
    pv = c.set_param("MPC_XY_VEL_MAX", 5.0, M.MAV_PARAM_TYPE_REAL32)
    assert pv is not None and pv.param_value == 5.0 and ap.params["MPC_XY_VEL_MAX"] == 5.0
    # int set, PX4 byte-wise encoding
    pv = c.set_param("COM_OBL_RC_ACT", param_wire_value(4, M.MAV_PARAM_TYPE_INT32), M.MAV_PARAM_TYPE_INT32)
    assert pv is not None and ap.params["COM_OBL_RC_ACT"] == 4
    # wrong type: PX4's "[pm] param types mismatch" and no PARAM_VALUE; NaN refused (unchanged value)
    pv = c.set_param("MPC_XY_VEL_MAX", 6.0, M.MAV_PARAM_TYPE_INT32)
    assert pv is None and ap.params["MPC_XY_VEL_MAX"] == 5.0
    assert "[pm] param types mismatch param: MPC_XY_VEL_MAX" in c.texts
    pv = c.set_param("MPC_XY_VEL_MAX", math.nan, M.MAV_PARAM_TYPE_REAL32)
    assert pv is not None and pv.param_value == 5.0 and ap.params["MPC_XY_VEL_MAX"] == 5.0
    # PX4 does not enforce the documented range on PARAM_SET
    pv = c.set_param("MPC_XY_VEL_MAX", 500.0, M.MAV_PARAM_TYPE_REAL32)
    assert pv is not None and pv.param_value == 500.0


def test_preflight_checks_and_force_arm(make_ap: Factory) -> None:
    ap, c = make_ap()
    c.step(5)
    assert c.command(ARM, 1) == M.MAV_RESULT_TEMPORARILY_REJECTED  # estimator not converged yet
    assert any("Preflight Fail" in t for t in c.texts) and not ap.armed
    c.step(250 * 3)
    assert c.command(ARM, 1) == M.MAV_RESULT_ACCEPTED and ap.armed
    assert c.command(ARM, 0) == M.MAV_RESULT_ACCEPTED and not ap.armed
    ap2, c2 = make_ap(seed=1)
    c2.step(5)
    # PX4 runs the checks for an external arm even with the force value 21196
    assert c2.command(ARM, 1, 21196) == M.MAV_RESULT_TEMPORARILY_REJECTED and not ap2.armed


def test_inject_failure_gated_and_gps_loss_blocks_arming(make_ap: Factory) -> None:
    ap, c = make_ap()
    inj = M.MAV_CMD_INJECT_FAILURE
    assert c.command(inj, M.FAILURE_UNIT_SENSOR_GPS, M.FAILURE_TYPE_OFF, 0) == M.MAV_RESULT_DENIED
    calls: list[tuple[int, int, float]] = []
    ap.register_failure_unit(200, lambda u, t, p3: calls.append((u, t, p3)) or t == 1)
    c.set_param("SYS_FAILURE_EN", param_wire_value(1, M.MAV_PARAM_TYPE_INT32), M.MAV_PARAM_TYPE_INT32)
    assert c.command(inj, 200, 1, 2) == M.MAV_RESULT_ACCEPTED and calls == [(200, 1, 2.0)]
    assert c.command(inj, 200, 5, 0) == M.MAV_RESULT_UNSUPPORTED
    assert c.command(inj, 777, 1, 0) == M.MAV_RESULT_UNSUPPORTED
    assert c.command(inj, M.FAILURE_UNIT_SENSOR_GPS, M.FAILURE_TYPE_OFF, 0) == M.MAV_RESULT_ACCEPTED
    c.step(250 * 3)
    assert not ap.health.gps_ok
    assert c.command(ARM, 1) == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert not c.last["SYS_STATUS"].onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_GPS
    assert c.command(inj, M.FAILURE_UNIT_SENSOR_GPS, M.FAILURE_TYPE_OK, 0) == M.MAV_RESULT_ACCEPTED
    c.step(250 * 2)
    assert c.command(ARM, 1) == M.MAV_RESULT_ACCEPTED


@pytest.mark.parametrize(("unit", "bit"), [
    (M.FAILURE_UNIT_SENSOR_GYRO, M.MAV_SYS_STATUS_SENSOR_3D_GYRO),
    (M.FAILURE_UNIT_SENSOR_ACCEL, M.MAV_SYS_STATUS_SENSOR_3D_ACCEL),
    (M.FAILURE_UNIT_SENSOR_MAG, M.MAV_SYS_STATUS_SENSOR_3D_MAG),
])
def test_sys_status_health_bit_follows_the_injected_unit(make_ap: Factory, unit: int, bit: int) -> None:
    ap, c = make_ap()
    c.set_param("SYS_FAILURE_EN", param_wire_value(1, M.MAV_PARAM_TYPE_INT32), M.MAV_PARAM_TYPE_INT32)
    c.step(250 * 3)
    assert c.last["SYS_STATUS"].onboard_control_sensors_health & bit
    assert c.command(M.MAV_CMD_INJECT_FAILURE, unit, M.FAILURE_TYPE_STUCK, 0) == M.MAV_RESULT_ACCEPTED
    c.step(250 * 2)
    assert not c.last["SYS_STATUS"].onboard_control_sensors_health & bit
    assert c.command(M.MAV_CMD_INJECT_FAILURE, unit, M.FAILURE_TYPE_OK, 0) == M.MAV_RESULT_ACCEPTED
    c.step(250 * 2)
    assert c.last["SYS_STATUS"].onboard_control_sensors_health & bit


def _takeoff(ap, c, alt: float = 2.0) -> None:
    c.step(250 * 3)
    c.set_param("MIS_TAKEOFF_ALT", alt, M.MAV_PARAM_TYPE_REAL32)
    assert c.command(ARM, 1) == M.MAV_RESULT_ACCEPTED
    assert c.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == M.MAV_RESULT_ACCEPTED
    c.wait(lambda: ap.mode == "AUTO.LOITER", 10.0, "takeoff complete")


def test_offboard_rules_and_loss_failsafe(make_ap: Factory) -> None:
    ap, c = make_ap(params={"COM_OBL_RC_ACT": 4.0, "COM_OF_LOSS_T": 0.5})
    _takeoff(ap, c)
    set_mode = M.MAV_CMD_DO_SET_MODE
    assert c.command(set_mode, 1, 6, 0) == M.MAV_RESULT_TEMPORARILY_REJECTED  # no setpoints yet
    c.send(M.MAVLink_set_position_target_local_ned_message(
        ap.time_boot_ms, 1, 1, M.MAV_FRAME_BODY_NED, VEL_ONLY, 0, 0, 0, 1.0, 0, 0, 0, 0, 0, 0, 0))
    c.service()
    # MAVSDK's pattern: one setpoint, then start offboard
    assert c.command(set_mode, 1, 6, 0) == M.MAV_RESULT_ACCEPTED and ap.mode == "OFFBOARD"
    # BODY_NED velocity is rotated by the current attitude (PX4: R * v_body)
    assert np.allclose(ap.offboard_sp.velocity, ap.estimate.R @ np.array([1.0, 0.0, 0.0]), atol=1e-3)
    c.step(int(250 * 0.4))
    assert ap.mode == "OFFBOARD"
    c.step(int(250 * 0.2))  # stream silent > COM_OF_LOSS_T -> COM_OBL_RC_ACT=4 (Land)
    assert ap.mode == "AUTO.LAND"
    assert any("no offboard signal" in t for t in c.texts)
    assert c.last["HEARTBEAT"].custom_mode in (encode_custom_mode("AUTO.LAND"), encode_custom_mode("OFFBOARD"))
    c.wait(lambda: ap.landed, 15.0, "landed")
    c.wait(lambda: not ap.armed, 3.0, "auto-disarm (COM_DISARM_LAND)")


def test_disarm_refused_in_air_and_mode_denials(make_ap: Factory) -> None:
    ap, c = make_ap(seed=2)
    _takeoff(ap, c)
    assert c.command(ARM, 0) == M.MAV_RESULT_TEMPORARILY_REJECTED and ap.armed
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 1, 0) == M.MAV_RESULT_TEMPORARILY_REJECTED  # MANUAL: no RC
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 99, 0) == M.MAV_RESULT_ACCEPTED  # PX4: no such mode, no change
    assert c.command(M.MAV_CMD_DO_SET_MODE, 0, 3, 0) == M.MAV_RESULT_ACCEPTED  # base mode without flags: no change
    assert ap.mode == "AUTO.LOITER"
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 3, 0) == M.MAV_RESULT_TEMPORARILY_REJECTED and ap.mode == "AUTO.LOITER"


def test_signing_rejects_unsigned_state_changes(make_ap: Factory) -> None:
    key = bytes(range(32))
    ap, c = make_ap(key=key)  # client does not sign
    c.step(250 * 3)
    assert c.command(ARM, 1) is None and not ap.armed
    assert ap.counters["rejected_unsigned"] == 1
    c.send(M.MAVLink_param_set_message(1, 1, b"MPC_XY_VEL_MAX", 3.0, M.MAV_PARAM_TYPE_REAL32))
    c.service()
    assert ap.params["MPC_XY_VEL_MAX"] == 12.0 and ap.counters["rejected_unsigned"] == 2
    c.send(M.MAVLink_timesync_message(0, 5))  # PX4 sign control: only RADIO_STATUS, ADSB, COLLISION unsigned
    c.service()
    assert not any(m.get_type() == "TIMESYNC" and m.ts1 == 5 for m in c.received)
    assert ap.counters["rejected_unsigned"] == 3
    wrong = make_ap(seed=1, key=key, client_key=bytes(32))[1]
    wrong.step(250 * 3)
    assert wrong.command(ARM, 1) is None and not wrong.ap.armed
    assert wrong.ap.counters["rejected_bad_signature"] == 1
    good = make_ap(seed=2, key=key, client_key=key)[1]
    good.step(250 * 3)
    assert good.command(ARM, 1) == M.MAV_RESULT_ACCEPTED and good.ap.armed
    assert good.last["HEARTBEAT"]._signed


def test_preflight_auto_disarm_and_takeoff_texts(make_ap: Factory) -> None:
    ap, c = make_ap(params={"COM_DISARM_PRFLT": 2.0})
    c.step(250 * 3)
    assert c.command(ARM, 1) == M.MAV_RESULT_ACCEPTED
    c.wait(lambda: not ap.armed, 2.5, "auto preflight disarm")
    assert any("auto preflight" in t for t in c.texts)
    assert c.command(ARM, 1) == M.MAV_RESULT_ACCEPTED
    assert c.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == M.MAV_RESULT_ACCEPTED
    c.wait(lambda: not ap.landed, 3.0, "lift-off")
    texts = "|".join(c.texts)
    assert "Using minimum takeoff altitude: 2.50 m" in texts and "Takeoff detected" in texts
    c.wait(lambda: ap.mode == "AUTO.LOITER", 8.0, "takeoff complete")
    assert abs(float(ap.estimate.position_ned[2]) + 2.5) < 0.25  # MIS_TAKEOFF_ALT default


def test_mavlink_signal_failure_silences_the_vehicle(make_ap: Factory) -> None:
    ap, c = make_ap(params={"SYS_FAILURE_EN": 1.0})
    c.step(250)
    inj = M.MAV_CMD_INJECT_FAILURE
    assert c.command(inj, M.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL, M.FAILURE_TYPE_OFF, 0) == M.MAV_RESULT_ACCEPTED
    c.received.clear()
    c.step(250)
    assert not c.received  # silent: no telemetry, no STATUSTEXT
    c.step(250 * 2)
    assert c.command(ARM, 1) is None and not ap.armed  # input has no effect either
    assert c.command(inj, M.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL, M.FAILURE_TYPE_OK, 0) == M.MAV_RESULT_ACCEPTED
    c.step(250)
    assert "HEARTBEAT" in {m.get_type() for m in c.received}


POS_ONLY = 0b0000_1101_1111_1000  # position (yaw, yaw rate ignored)
POS_YAW = 0b0000_1001_1111_1000  # position + yaw
VEL_YAWRATE = 0b0000_0101_1100_0111  # velocity + yaw rate


def test_offboard_position_yaw_and_yaw_rate_limits(make_ap: Factory) -> None:
    ap, c = make_ap(seed=4)
    _takeoff(ap, c)
    start = ap.estimate.position_ned.copy()
    target = start + np.array([2.0, -1.0, -0.5])

    def sp(mask: int, pos: np.ndarray, yaw: float = 0.0, yaw_rate: float = 0.0, vel=(0.0, 0.0, 0.0)) -> None:
        c.send(M.MAVLink_set_position_target_local_ned_message(
            ap.time_boot_ms, 1, 1, M.MAV_FRAME_LOCAL_NED, mask, *pos, *vel, 0, 0, 0, yaw, yaw_rate))
        c.service()

    sp(POS_YAW, target, yaw=math.pi / 2)
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0) == M.MAV_RESULT_ACCEPTED
    for _ in range(8 * 5):
        sp(POS_YAW, target, yaw=math.pi / 2)
        c.step(50)
    assert float(np.linalg.norm(ap.estimate.position_ned - target)) < 0.3
    assert abs(ap.estimate.yaw - math.pi / 2) < 0.1
    # A yaw-rate setpoint far above MPC_YAWRAUTO_MAX (45 deg/s) turns at that limit.
    rates = []
    for _ in range(3 * 5):
        sp(VEL_YAWRATE, target, yaw_rate=3.0)
        for _k in range(50):
            c.step()
            rates.append(float(ap.estimate.rates_frd[2]))
    late = np.array(rates[len(rates) // 2:])
    assert 0.6 < float(np.mean(late)) <= math.radians(45) * 1.1
    assert ap.mode == "OFFBOARD" and np.all(np.isfinite(ap.motor_cmd))


def test_gps_loss_in_flight_lands_and_rtl_returns_home(make_ap: Factory) -> None:
    ap, c = make_ap(seed=6, params={"SYS_FAILURE_EN": 1.0, "RTL_RETURN_ALT": 3.0})
    _takeoff(ap, c)
    home = np.array(ap.home_ned)
    # Fly 3 m north in offboard, then RTL: climb to RTL_RETURN_ALT, fly home, land.
    target = ap.estimate.position_ned + np.array([3.0, 0.0, 0.0])
    for k in range(5 * 5):
        c.send(M.MAVLink_set_position_target_local_ned_message(
            ap.time_boot_ms, 1, 1, M.MAV_FRAME_LOCAL_NED, POS_ONLY, *target, 0, 0, 0, 0, 0, 0, 0, 0))
        c.service()
        if k == 0:
            assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0) == M.MAV_RESULT_ACCEPTED
        c.step(50)
    assert c.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == M.MAV_RESULT_ACCEPTED and ap.mode == "AUTO.RTL"
    top = []
    c.wait(lambda: (top.append(float(ap.estimate.position_ned[2])) or True) and ap.landed, 30.0, "RTL landing")
    assert min(top) < home[2] - 2.7  # climbed to about RTL_RETURN_ALT
    assert float(np.linalg.norm(ap.estimate.position_ned[0:2] - home[0:2])) < 0.5
    c.wait(lambda: not ap.armed, 3.0, "auto-disarm")
    # GPS lost while holding: local position invalid -> failsafe Land on baro altitude.
    assert c.command(ARM, 1) == M.MAV_RESULT_ACCEPTED
    assert c.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == M.MAV_RESULT_ACCEPTED
    c.wait(lambda: ap.mode == "AUTO.LOITER", 10.0, "takeoff")
    inj = M.MAV_CMD_INJECT_FAILURE
    assert c.command(inj, M.FAILURE_UNIT_SENSOR_GPS, M.FAILURE_TYPE_OFF, 0) == M.MAV_RESULT_ACCEPTED
    c.wait(lambda: ap.mode == "AUTO.LAND", 2.0, "failsafe land")
    assert any("no local position" in t for t in c.texts)
    c.wait(lambda: ap.landed, 15.0, "landed without GPS")
    assert ap.sim.true_state().position_enu_m[2] < 0.3 and not ap.sim.collisions()


def test_link_errors_name_the_problem(make_ap: Factory) -> None:
    import pytest

    from hil.autopilot import Autopilot, AutopilotConfig, LinkConfig, LinkError

    ap, _c = make_ap()
    with pytest.raises(LinkError, match="no link named 'gcs'"):
        ap.service_links(["gcs"])
    taken = ap.links["offboard"].local_port
    cfg = AutopilotConfig(links=[LinkConfig(name="dup", local_port=taken, remote_port=9)])
    with pytest.raises(LinkError, match=f"'dup'.*{taken}"):
        Autopilot(ap.sim, cfg, seed=0)


def test_offboard_attitude_target_tilts_and_accelerates(make_ap: Factory) -> None:
    ap, c = make_ap(seed=8)
    _takeoff(ap, c)
    hover = ap.hover_thrust
    pitch = math.radians(-5.0)  # nose down (FRD pitch < 0) -> accelerate forward
    yaw = ap.estimate.yaw
    cy, sy, cp, sp_ = math.cos(yaw / 2), math.sin(yaw / 2), math.cos(pitch / 2), math.sin(pitch / 2)
    q = [cy * cp, -sy * sp_, cy * sp_, sy * cp]  # (w, x, y, z) of yaw then pitch (ZYX)
    v0 = ap.estimate.velocity_ned.copy()
    for k in range(2 * 20):
        c.send(M.MAVLink_set_attitude_target_message(ap.time_boot_ms, 1, 1, 0b0000_0111, q, 0, 0, 0,
                                                     hover / math.cos(pitch)))
        c.service()
        if k == 0:
            assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0) == M.MAV_RESULT_ACCEPTED
        c.step(12)
    assert ap.mode == "OFFBOARD" and ap.offboard_kind == "attitude"
    assert abs(ap.estimate.pitch - pitch) < math.radians(1.5)
    dv = ap.estimate.velocity_ned - v0
    forward = np.array([math.cos(yaw), math.sin(yaw)])
    assert float(np.dot(dv[0:2], forward)) > 0.8  # ~0.86 m/s^2 for ~1.9 s
    assert abs(float(dv[2])) < 0.5
