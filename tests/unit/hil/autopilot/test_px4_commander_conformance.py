"""PX4 conformance of modes, arming, offboard, failsafes, RTL and commands.  Each
test names the PX4 source it follows and talks to the emulator over UDP as a client would
(pymavlink, hil.autopilot.testing.LockstepClient), in lockstep (sim-time waits)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as M

from hil.autopilot.modes import encode_custom_mode
from hil.autopilot.telemetry import ned_to_geodetic, param_wire_value

Factory = Any  # the make_ap fixture (conftest.py)
HZ = 250
ARM = M.MAV_CMD_COMPONENT_ARM_DISARM
SET_MODE = M.MAV_CMD_DO_SET_MODE
CUSTOM = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
VEL_ONLY = 0b0000_1101_1100_0111
POS_ONLY = 0b0000_1101_1111_1000
TR = M.MAV_RESULT_TEMPORARILY_REJECTED
OK = M.MAV_RESULT_ACCEPTED


def _takeoff(ap: Any, c: Any, alt: float = 2.0) -> None:
    c.step(HZ * 3)
    c.set_param("MIS_TAKEOFF_ALT", alt, M.MAV_PARAM_TYPE_REAL32)
    assert c.command(ARM, 1) == OK
    assert c.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == OK
    c.wait(lambda: ap.mode == "AUTO.LOITER", 10.0, "takeoff complete")


def _sp(ap: Any, c: Any, frame: int, mask: int, *vals: float) -> None:
    v = list(vals) + [0.0] * (11 - len(vals))
    c.send(M.MAVLink_set_position_target_local_ned_message(ap.time_boot_ms, 1, 1, frame, mask, *v))
    c.service()


def _set_int_param(c: Any, name: str, value: int) -> None:
    assert c.set_param(name, param_wire_value(value, M.MAV_PARAM_TYPE_INT32), M.MAV_PARAM_TYPE_INT32) is not None


def test_set_mode_message_is_do_set_mode(make_ap: Factory) -> None:
    """PX4 src/modules/mavlink/mavlink_receiver.cpp, MavlinkReceiver::handle_message_set_mode:
    SET_MODE becomes VEHICLE_CMD_DO_SET_MODE (param1 base_mode, param2/3 main/sub mode of
    custom_mode); the commander answers with COMMAND_ACK for DO_SET_MODE (MAVROS set_mode)."""
    ap, c = make_ap()
    c.step(HZ * 3)
    _sp(ap, c, M.MAV_FRAME_LOCAL_NED, VEL_ONLY, 0, 0, 0, 0, 0, 0)
    c.acks.clear()
    c.send(M.MAVLink_set_mode_message(1, CUSTOM, encode_custom_mode("OFFBOARD")))
    c.service()
    assert ap.mode == "OFFBOARD" and c.acks == [(SET_MODE, OK)]
    c.acks.clear()
    c.send(M.MAVLink_set_mode_message(1, CUSTOM, encode_custom_mode("POSCTL")))  # no RC
    c.service()
    assert ap.mode == "OFFBOARD" and c.acks == [(SET_MODE, TR)]
    c.send(M.MAVLink_set_mode_message(1, CUSTOM, encode_custom_mode("AUTO.LOITER")))
    c.step(HZ)
    assert ap.mode == "AUTO.LOITER" and c.last["HEARTBEAT"].custom_mode == encode_custom_mode("AUTO.LOITER")
    c.send(M.MAVLink_set_mode_message(7, CUSTOM, encode_custom_mode("OFFBOARD")))  # another system's
    c.service()
    assert ap.mode == "AUTO.LOITER"


def test_do_set_mode_mapping(make_ap: Factory) -> None:
    """PX4 src/modules/commander/Commander.cpp, Commander::handle_command,
    VEHICLE_CMD_DO_SET_MODE: AUTO with sub-mode 0 is MISSION; base-mode-only requests are
    mapped (AUTO -> MISSION, MANUAL_INPUT|GUIDED -> POSCTL, ...); an unsupported AUTO
    sub-mode and a mode that cannot run now are TEMPORARILY_REJECTED; a main mode PX4 does
    not know changes nothing and is ACCEPTED.  NAV_LOITER_UNLIM is not a command PX4 takes."""
    ap, c = make_ap()
    c.step(HZ * 3)
    c.texts.clear()
    assert c.command(SET_MODE, CUSTOM, 4, 0) == TR and "AUTO.MISSION" in "".join(c.texts)  # no mission
    assert c.command(SET_MODE, M.MAV_MODE_FLAG_AUTO_ENABLED, 0, 0) == TR
    assert c.command(SET_MODE, M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED, 0, 0) == TR
    c.texts.clear()
    assert c.command(SET_MODE, CUSTOM, 4, 1) == TR and "Unsupported auto mode" in c.texts  # AUTO.READY
    assert c.command(SET_MODE, CUSTOM, 4, 7) == TR  # AUTO.RTGS
    assert c.command(SET_MODE, CUSTOM, 99, 0) == OK and ap.mode == "AUTO.LOITER"
    assert c.command(SET_MODE, CUSTOM, 4, 5) == OK and ap.mode == "AUTO.RTL"
    assert c.command(M.MAV_CMD_NAV_LOITER_UNLIM) == M.MAV_RESULT_UNSUPPORTED


def test_no_rc_means_no_manual_modes(make_ap: Factory) -> None:
    """PX4 src/modules/commander/ModeUtil/mode_requirements.cpp (mode_req_manual_control) and
    Commander::handle_command DO_SET_MODE -> printRejectMode: POSCTL, ALTCTL, STABILIZED,
    MANUAL, ACRO need manual control; without RC they are TEMPORARILY_REJECTED, so nothing
    can be armed in them either."""
    ap, c = make_ap()
    c.step(HZ * 3)
    for main in (1, 2, 3, 5, 7):  # MANUAL, ALTCTL, POSCTL, ACRO, STABILIZED
        c.texts.clear()
        assert c.command(SET_MODE, CUSTOM, main, 0) == TR, main
        assert any("not possible" in t for t in c.texts)
        assert ap.mode == "AUTO.LOITER"
    assert c.command(ARM, 1) == OK  # in Hold


def test_offboard_frames_and_type_mask(make_ap: Factory) -> None:
    """PX4 src/modules/mavlink/mavlink_receiver.cpp,
    MavlinkReceiver::handle_message_set_position_target_local_ned: LOCAL_NED and BODY_NED
    only (others: STATUSTEXT "coordinate frame N unsupported", no offboard signal); BODY_NED
    velocity is R * v_body and is dropped whole when one velocity axis is ignored; BODY_NED
    has no position; a setpoint with nothing in it is "invalid" and no signal."""
    ap, c = make_ap()
    c.step(HZ * 3)
    for frame in (M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_OFFSET_NED):
        c.texts.clear()
        _sp(ap, c, frame, VEL_ONLY, 0, 0, 0, 1.0, 0, 0)
        assert c.texts == [f"SET_POSITION_TARGET_LOCAL_NED coordinate frame {frame} unsupported"]
        assert ap.offboard_last_ns is None
    assert c.command(SET_MODE, CUSTOM, 6, 0) == TR
    c.texts.clear()
    _sp(ap, c, M.MAV_FRAME_BODY_NED, VEL_ONLY | 0b10000, 0, 0, 0, 1.0, 0, 0)  # vy ignored -> no velocity
    assert ap.offboard_last_ns is None and "SET_POSITION_TARGET_LOCAL_NED invalid" in c.texts
    _sp(ap, c, M.MAV_FRAME_BODY_NED, POS_ONLY, 1.0, 2.0, -3.0)  # BODY_NED position: not taken
    assert ap.offboard_last_ns is None
    _sp(ap, c, M.MAV_FRAME_LOCAL_NED, 0b0000_1111_1111_1111)  # nothing used
    assert ap.offboard_last_ns is None
    _sp(ap, c, M.MAV_FRAME_BODY_NED, VEL_ONLY, 0, 0, 0, 1.0, 0.5, -0.2)
    assert np.allclose(ap.offboard_sp.velocity, ap.estimate.R @ np.array([1.0, 0.5, -0.2]), atol=1e-12)
    assert np.all(np.isnan(ap.offboard_sp.position)) and ap.offboard_kind == "velocity"
    assert c.command(SET_MODE, CUSTOM, 6, 0) == OK


def test_offboard_loss_follows_px4_fallback_chain_and_heartbeat_base_mode(make_ap: Factory) -> None:
    """PX4 src/modules/commander/failsafe/failsafe.cpp, Failsafe::fromOffboardLossActParam,
    and failsafe/framework.cpp, FailsafeBase::getSelectedAction: COM_OBL_RC_ACT 0 (Position),
    1 (Altitude) and 2 (Manual) cannot run without RC and fall back to Hold (AUTO.LOITER).
    HEARTBEAT base_mode from vehicle_control_mode (streams/HEARTBEAT.hpp): armed OFFBOARD 145,
    armed AUTO 157."""
    ap, c = make_ap(seed=3, params={"COM_OF_LOSS_T": 0.5})
    _takeoff(ap, c)
    c.step(HZ)
    assert c.last["HEARTBEAT"].base_mode == 157
    for action in (0, 1, 2):
        _set_int_param(c, "COM_OBL_RC_ACT", action)
        target = ap.estimate.position_ned.copy()
        for k in range(10):
            _sp(ap, c, M.MAV_FRAME_LOCAL_NED, POS_ONLY, *target)
            if k == 0:
                assert c.command(SET_MODE, CUSTOM, 6, 0) == OK
            c.step(HZ // 10)
        assert ap.mode == "OFFBOARD" and c.last["HEARTBEAT"].base_mode == 145
        c.texts.clear()
        c.wait(lambda: ap.mode != "OFFBOARD", 1.0, "offboard loss")
        assert ap.mode == "AUTO.LOITER", (action, ap.mode)
        assert any("no offboard signal, Hold" in t for t in c.texts)
        c.step(HZ // 2)
        assert ap.armed and not ap.landed


def test_arm_disarm_results_and_force(make_ap: Factory) -> None:
    """PX4 src/modules/commander/Commander.cpp, Commander::handle_command
    VEHICLE_CMD_COMPONENT_ARM_DISARM: a refused arm/disarm (TRANSITION_DENIED) is
    TEMPORARILY_REJECTED; 21196 forces a disarm, never an external arm
    (``arm(reason, cmd.from_external || !forced)``); param1 other than 0/1 is unsupported.
    Commander::disarm: "Disarming denied: not landed"."""
    ap, c = make_ap(seed=1)
    c.step(5)
    assert c.command(ARM, 1, 21196) == TR and not ap.armed  # checks still run
    assert c.command(ARM, 3) == M.MAV_RESULT_UNSUPPORTED
    _takeoff(ap, c)
    c.texts.clear()
    assert c.command(ARM, 0) == TR and ap.armed and "Disarming denied: not landed" in c.texts
    assert c.command(ARM, 0, 21196) == OK and not ap.armed  # forced disarm in the air


def test_auto_disarm_text_and_mode_after_disarm(make_ap: Factory) -> None:
    """PX4 src/modules/commander/Commander.cpp, Commander::disarm: "Disarmed by %s" with
    arm_disarm_reason_str (auto_disarm_land -> "landing"), and "Switch back to Hold mode
    after autonomous landing" (an auto mode becomes AUTO.LOITER).  EXTENDED_SYS_STATE
    (streams/EXTENDED_SYS_STATE.hpp) says LANDING while the setpoint is a land setpoint."""
    ap, c = make_ap(seed=2, params={"COM_DISARM_LAND": 0.5})
    _takeoff(ap, c, alt=1.5)
    assert c.command(M.MAV_CMD_NAV_LAND) == OK and ap.mode == "AUTO.LAND"
    c.step(HZ // 2)
    assert c.last["EXTENDED_SYS_STATE"].landed_state == M.MAV_LANDED_STATE_LANDING
    c.wait(lambda: not ap.armed, 15.0, "landed and disarmed")
    assert "Disarmed by landing" in c.texts and ap.mode == "AUTO.LOITER"


def test_rtl_on_the_ground_and_cone_return_altitude(make_ap: Factory) -> None:
    """PX4 src/modules/navigator/rtl.cpp: RTL::on_activation "For safety reasons don't go
    into RTL if landed"; calculate_return_alt_from_cone_half_angle: within RTL_MIN_DIST the
    return altitude is min(RTL_RETURN_ALT, dist / tan(RTL_CONE_ANG)) (at least 2 x
    NAV_ACC_RAD), further out RTL_RETURN_ALT, never below the current altitude.  Final
    descent reports EXTENDED_SYS_STATE LANDING."""
    ap, c = make_ap(seed=4, params={"RTL_RETURN_ALT": 20.0, "NAV_ACC_RAD": 0.5, "RTL_MIN_DIST": 10.0,
                                    "COM_DISARM_PRFLT": 3.0})
    c.step(HZ * 3)
    assert c.command(ARM, 1) == OK
    assert c.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == OK and ap.mode == "AUTO.RTL"
    c.step(HZ * 2)
    assert ap.landed and ap.sim.true_state().position_enu_m[2] < 0.2  # no RTL take-off
    c.wait(lambda: not ap.armed, 2.0, "preflight auto-disarm")
    assert ap.mode == "AUTO.LOITER"
    _takeoff(ap, c)
    target = np.array(ap.home_ned) + np.array([4.0, 0.0, -2.0])
    for k in range(6 * 5):
        _sp(ap, c, M.MAV_FRAME_LOCAL_NED, POS_ONLY, *target)
        if k == 0:
            assert c.command(SET_MODE, CUSTOM, 6, 0) == OK
        c.step(50)
    assert float(np.linalg.norm(ap.estimate.position_ned - target)) < 0.3
    home_amsl = ap.cfg.home_alt_m - ap.home_ned[2]
    assert abs(ap.rtl_return_alt_amsl() - (home_amsl + 4.0)) < 0.3  # the cone at 45 deg
    c.set_param("RTL_MIN_DIST", 3.0, M.MAV_PARAM_TYPE_REAL32)
    assert abs(ap.rtl_return_alt_amsl() - (home_amsl + 20.0)) < 1e-6  # outside: RTL_RETURN_ALT
    c.set_param("RTL_MIN_DIST", 10.0, M.MAV_PARAM_TYPE_REAL32)
    assert c.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == OK and "Returning to launch" in c.texts
    heights: list[float] = []
    states: set[int] = set()

    def seen() -> bool:
        heights.append(ap.home_ned[2] - float(ap.estimate.position_ned[2]))
        if "EXTENDED_SYS_STATE" in c.last:
            states.add(int(c.last["EXTENDED_SYS_STATE"].landed_state))
        return ap.landed

    c.wait(seen, 30.0, "RTL landing")
    assert 3.5 < max(heights) < 4.6  # climbed to the cone, not to RTL_RETURN_ALT (20 m)
    assert M.MAV_LANDED_STATE_LANDING in states
    assert float(np.linalg.norm(ap.estimate.position_ned[0:2] - np.array(ap.home_ned[0:2]))) < 0.5


def test_takeoff_relative_to_current_altitude_with_yaw(make_ap: Factory) -> None:
    """PX4 src/modules/navigator/takeoff.cpp, Takeoff::set_takeoff_position (v1.14): the
    minimum is MIS_TAKEOFF_ALT above the current altitude; navigator_main.cpp NAV_TAKEOFF
    takes param4 as the yaw."""
    ap, c = make_ap(seed=5)
    _takeoff(ap, c, alt=1.5)
    z0 = float(ap.estimate.position_ned[2])
    yaw = 1.2
    assert c.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, yaw, math.nan, math.nan, math.nan) == OK
    c.wait(lambda: ap.mode == "AUTO.LOITER", 10.0, "second takeoff")
    c.step(HZ * 2)
    assert abs(float(ap.estimate.position_ned[2]) - (z0 - 1.5)) < 0.25
    assert abs(ap.estimate.yaw - yaw) < 0.1


def test_do_reposition_set_home_get_home(make_ap: Factory) -> None:
    """PX4 src/modules/commander/Commander.cpp, Commander::handle_command:
    VEHICLE_CMD_DO_REPOSITION (MAV_DO_REPOSITION_FLAGS_CHANGE_MODE -> AUTO.LOITER) with
    navigator_main.cpp flying to param5/6/7 (MAVSDK goto_location, QGC "Go to");
    VEHICLE_CMD_DO_SET_HOME (param1 1 = here, else lat/lon/alt); MAV_CMD_GET_HOME_POSITION
    (mavlink_receiver.cpp) sends HOME_POSITION."""
    ap, c = make_ap(seed=6)
    _takeoff(ap, c)
    cfg = ap.cfg
    goal = ap.estimate.position_ned + np.array([3.0, -2.0, -0.5])
    lat, lon, alt = ned_to_geodetic(float(goal[0]), float(goal[1]), float(goal[2]), cfg.home_lat_deg, cfg.home_lon_deg,
                                    cfg.home_alt_m)
    c.acks.clear()
    c.send(M.MAVLink_command_int_message(1, 1, M.MAV_FRAME_GLOBAL, M.MAV_CMD_DO_REPOSITION, 0, 0, -1,
                                         M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, math.nan,
                                         round(lat * 1e7), round(lon * 1e7), alt))
    c.service()
    assert c.acks == [(M.MAV_CMD_DO_REPOSITION, OK)] and ap.mode == "AUTO.LOITER"
    c.step(HZ * 6)
    assert float(np.linalg.norm(ap.estimate.position_ned - goal)) < 0.4
    hlat, hlon, halt = ned_to_geodetic(10.0, 5.0, 0.0, cfg.home_lat_deg, cfg.home_lon_deg, cfg.home_alt_m)
    assert c.command(M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, hlat, hlon, halt) == OK  # float32 lat/lon: ~1 m
    assert np.allclose(ap.home_ned, (10.0, 5.0, 0.0), atol=1.5)
    c.acks.clear()
    c.send(M.MAVLink_command_int_message(1, 1, M.MAV_FRAME_GLOBAL, M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, 0, 0,
                                         round(hlat * 1e7), round(hlon * 1e7), halt))
    c.service()
    assert c.acks == [(M.MAV_CMD_DO_SET_HOME, OK)]
    assert np.allclose(ap.home_ned, (10.0, 5.0, 0.0), atol=0.05)
    assert c.command(M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, math.nan, hlon, halt) == M.MAV_RESULT_DENIED
    c.received.clear()
    assert c.command(M.MAV_CMD_GET_HOME_POSITION) == OK
    hp = c.last["HOME_POSITION"]
    assert abs(hp.x - 10.0) < 0.05 and abs(hp.y - 5.0) < 0.05
    assert c.command(M.MAV_CMD_DO_SET_HOME, 1) == OK
    assert np.allclose(ap.home_ned, ap.estimate.position_ned, atol=1e-9)


def test_flight_termination(make_ap: Factory) -> None:
    """PX4 src/modules/commander/Commander.cpp, Commander::handle_command
    VEHICLE_CMD_DO_FLIGHTTERMINATION: param1 > 1.5 lockdown (motors off), > 0.5 terminate,
    else clear both; always ACCEPTED.  AUTOPILOT_VERSION advertises FLIGHT_TERMINATION."""
    ap, c = make_ap(seed=7)
    c.step(HZ * 3)
    assert c.command(ARM, 1) == OK
    assert c.command(M.MAV_CMD_DO_FLIGHTTERMINATION, 2) == OK
    c.step(10)
    assert ap.armed and np.all(ap.motor_cmd == 0)
    assert c.command(M.MAV_CMD_DO_FLIGHTTERMINATION, 1) == OK and not ap.armed
    c.step(HZ)
    assert c.last["HEARTBEAT"].system_status == M.MAV_STATE_FLIGHT_TERMINATION
    assert c.command(ARM, 1) == TR
    assert c.command(M.MAV_CMD_DO_FLIGHTTERMINATION, 0) == OK
    assert c.command(ARM, 1) == OK and not ap.lockdown


def test_land_while_moving_lands_at_the_braking_stop_point(make_ap: Factory) -> None:
    """PX4 src/modules/navigator/land.cpp, Land::on_activation: a rotary wing's land point is
    moved by Navigator::preproject_stop_point (navigator_main.cpp) to where it can stop,
    computeBrakingDistanceFromVelocity (lib/mathlib/math/TrajMath.hpp) = v (v / (2
    MPC_ACC_HOR) + 0.6 s) along the course over ground, "otherwise the vehicle will overshoot
    and go back". Offboard at 2 m/s north, then NAV_LAND: the vehicle never flies back south
    and touches down near the projected point (the acceptance's offboard_loss check once
    landed at 1.0 m/s flying back to where the failsafe began)."""
    ap, c = make_ap(seed=4, params={"COM_DISARM_LAND": -1.0})
    _takeoff(ap, c, alt=2.0)
    for k in range(40):  # 4 s of velocity setpoints, 2 m/s north
        _sp(ap, c, M.MAV_FRAME_LOCAL_NED, VEL_ONLY, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0)
        if k == 0:
            assert c.command(SET_MODE, CUSTOM, 6, 0) == OK
        c.step(HZ // 10)
    assert ap.mode == "OFFBOARD"
    v = float(ap.estimate.velocity_ned[0])
    assert v > 1.5
    start_n = float(ap.estimate.position_ned[0])
    expect_n = start_n + v * (v / (2.0 * 3.0) + 0.6)  # MPC_ACC_HOR 3 (PX4's default)
    assert c.command(M.MAV_CMD_NAV_LAND) == OK and ap.mode == "AUTO.LAND"
    min_vn = math.inf
    for _ in range(80):
        c.step(HZ // 10)
        min_vn = min(min_vn, float(ap.estimate.velocity_ned[0]))
        if ap.landed:
            break
    assert ap.landed
    assert min_vn > -0.3, min_vn  # no fly-back
    assert abs(float(ap.estimate.position_ned[0]) - expect_n) < 0.5
