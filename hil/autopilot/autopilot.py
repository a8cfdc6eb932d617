"""The PX4-SITL-like autopilot: sensors -> EKF -> commander -> controllers -> mixer -> sim.

Lockstep contract (for the runner): ``step()`` advances physics by one tick with the motor
commands computed at the previous tick, then reads the sensors due at the new sim time,
runs the estimator, the commander and the controllers, and sends the telemetry due at the
new time.  ``step()`` never reads the links: MAVLink input takes effect only when
``service_links()`` is called, at the sim time of that call.
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink
from pymavlink.dialects.v20.common import MAVLink_message

from hil.autopilot import telemetry as tm
from hil.autopilot.commander import (
    ACCEPTED,
    DENIED,
    FAILED,
    FORCE_MAGIC,
    SEV_CRITICAL,
    SEV_INFO,
    SEV_WARNING,
    TEMPORARILY_REJECTED,
    UNSUPPORTED,
    Commander,
    Health,
    TakeoffTarget,
)
from hil.autopilot.config import AutopilotConfig
from hil.autopilot.control import (
    AttitudeController,
    AttitudeSetpoint,
    LandDetector,
    Mixer,
    PositionController,
    RateController,
    Setpoint,
)
from hil.autopilot.errors import LinkError
from hil.autopilot.estimator import Estimate, Estimator
from hil.autopilot.link import UdpLink
from hil.autopilot.modes import SET_MODE_AUTO_SUBS, MainMode, mode_from_base_mode, mode_from_ids
from hil.autopilot.params import Params
from hil.autopilot.paramserver import ParamServer
from hil.autopilot.tlog import TlogWriter
from vehicle import frames

M = mavlink
FailureHandler = Callable[[int, int, float], bool]

# MAV_CMD_INJECT_FAILURE units the emulator handles itself.
UNIT_GYRO = M.FAILURE_UNIT_SENSOR_GYRO
UNIT_ACCEL = M.FAILURE_UNIT_SENSOR_ACCEL
UNIT_MAG = M.FAILURE_UNIT_SENSOR_MAG
UNIT_BARO = M.FAILURE_UNIT_SENSOR_BARO
UNIT_GPS = M.FAILURE_UNIT_SENSOR_GPS
UNIT_MOTOR = M.FAILURE_UNIT_SYSTEM_MOTOR
UNIT_MAVLINK = M.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL
SENSOR_UNITS = (UNIT_GYRO, UNIT_ACCEL, UNIT_MAG, UNIT_BARO, UNIT_GPS)
F_OK, F_OFF, F_STUCK, F_GARBAGE = (
    M.FAILURE_TYPE_OK,
    M.FAILURE_TYPE_OFF,
    M.FAILURE_TYPE_STUCK,
    M.FAILURE_TYPE_GARBAGE,
)

POS_CTL_PERIOD_NS = 20_000_000  # 50 Hz position/velocity control
HEADING_PERIOD_NS = 100_000_000  # emulated heading sensor (stands in for the magnetometer)
IDLE_THRUST = 0.0  # armed on the ground, not taking off
MAVLINK_SIGNING_EPOCH_UNIX_S = 1_420_070_400  # 2015-01-01T00:00:00Z


def signing_timestamp_now() -> int:
    """MAVLink 2 signing timestamp (10 us units since 2015) from the wall clock.

    The one wall-clock value in the emulator: receivers accept a new signed stream only
    when its timestamp is within a minute of their own clock (MAVLink signing spec), so a
    sim-time timestamp would be refused by real tools.  It only affects signature bytes.
    """
    return int((time.time() - MAVLINK_SIGNING_EPOCH_UNIX_S) * 100_000)

COUNTER_NAMES = (
    "messages_received",
    "bad_crc",
    "bad_data",
    "unknown_id",
    "rejected_unsigned",
    "rejected_bad_signature",
    "other_target",
    "invalid_fields",
    "unsupported_messages",
    "unsupported_commands",
    "parse_errors",
)


class Autopilot:
    def __init__(self, sim: Any, config: AutopilotConfig, seed: int) -> None:
        self.sim = sim
        self.cfg = config
        self.params = Params(config.params)
        self.rng = np.random.default_rng(seed)
        self.events: list[tuple[int, str]] = []
        self.counters: dict[str, int] = dict.fromkeys(COUNTER_NAMES, 0)
        self.failures: dict[int, int] = {}
        self._failure_handlers: dict[int, FailureHandler] = {}
        self._stuck: dict[int, Any] = {}
        self.time_ns: int = int(sim.time_ns)
        self._text_id = 0

        qp = sim.quad.params
        pos_flu = np.asarray(qp.motor_positions_flu_m, dtype=float)
        pos_frd = frames.flu_to_frd(pos_flu)
        # FLU -> FRD of a diagonal inertia keeps the diagonal (C J C^T with C = diag(1,-1,-1)).
        c = np.diag([1.0, -1.0, -1.0])
        inertia_frd = c @ np.asarray(qp.inertia, dtype=float) @ c.T
        # A CCW rotor (+1) makes a clockwise (seen from above) reaction torque: + about FRD z.
        self.mixer = Mixer(pos_frd, np.asarray(qp.spin_dirs, dtype=float), float(qp.max_thrust_per_motor_n),
                           float(qp.k_torque_m), inertia_frd)
        self.hover_thrust = float(qp.hover_command)
        self.est = Estimator()
        self.commander = Commander(self.params, config.boot_mode, self._emit)
        self.param_server = ParamServer(
            self.params, config.system_id, config.component_id, lambda text, sev: self._emit(self.time_ns, text, sev),
            self.counters,
        )
        self.pos_ctl = PositionController(self.hover_thrust)
        self.att_ctl = AttitudeController()
        self.rate_ctl = RateController()
        self.land_det = LandDetector()
        self.health = Health()
        self.motor_cmd = np.zeros(4)
        self.rates_sp = np.zeros(3)
        self.thrust = 0.0
        self.yaw_sp = 0.0
        self._last_ctrl_ns: int | None = None
        self._last_pos_ns: int | None = None
        self._att_sp: AttitudeSetpoint | None = None
        self._hold_pos: np.ndarray | None = None
        self._hold_yaw = 0.0
        self._mode_seen = self.commander.mode
        self._rtl_phase = 0
        self.sp_type: str | None = None  # navigator setpoint type: "takeoff", "land" or None
        self._reposition: tuple[np.ndarray, float] | None = None  # DO_REPOSITION awaiting AUTO.LOITER
        self.lockdown = False  # DO_FLIGHTTERMINATION param1 > 1.5: motors off
        self.imu_frd: tuple[np.ndarray, np.ndarray] | None = None  # newest (accel, gyro) the EKF used
        self.baro_alt_m = 0.0  # newest baro altitude above the origin the EKF used
        self.offboard_sp: Setpoint | None = None
        self.offboard_att: AttitudeSetpoint | None = None
        self.offboard_rates: np.ndarray | None = None
        self.offboard_thrust = 0.0
        self.offboard_kind: str | None = None
        self.offboard_last_ns: int | None = None

        # Local NED origin: where the vehicle is when the autopilot starts (as PX4's EKF
        # origin is where it initialises); home is set there too and again at arming.
        st = sim.true_state()
        self._origin_enu = np.asarray(st.position_enu_m, dtype=float).copy()
        self.home_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)

        self.tlog = TlogWriter(config.tlog_path) if config.tlog_path is not None else None
        self.links: dict[str, UdpLink] = {}
        self.schedules: dict[str, tm.StreamSchedule] = {}
        key = config.signing_key
        try:
            for i, lc in enumerate(config.links):
                link = UdpLink(
                    lc, config.system_id, config.component_id, key, i,
                    signing_timestamp_now(), record=self._record_out,
                )
                self.links[lc.name] = link
                base = tm.ONBOARD_RATES_HZ if lc.mode == "onboard" else tm.NORMAL_RATES_HZ
                rates = dict(base)
                rates.update(config.stream_rates_hz)
                rates.update(lc.stream_rates_hz)
                self.schedules[lc.name] = tm.StreamSchedule(rates)
        except Exception:
            self.close()
            raise
        self._process_tick()

    # ------------------------------------------------------------------ public state
    @property
    def mode(self) -> str:
        return self.commander.mode

    @property
    def armed(self) -> bool:
        return self.commander.armed

    @property
    def landed(self) -> bool:
        return self.land_det.landed

    @property
    def estimate(self) -> Estimate:
        return self.est.out

    @property
    def att_sp(self) -> AttitudeSetpoint | None:
        """The attitude setpoint the position controller gave last (None on the ground)."""
        return self._att_sp

    @property
    def time_boot_ms(self) -> int:
        return self.time_ns // 1_000_000

    def register_failure_unit(self, unit: int, handler: FailureHandler) -> None:
        """MAV_CMD_INJECT_FAILURE for ``unit`` calls ``handler(unit, failure_type, param3)``."""
        self._failure_handlers[int(unit)] = handler

    # ------------------------------------------------------------------ the tick
    def step(self) -> None:
        self.sim.quad.set_motor_commands(self.motor_cmd)
        self.sim.step()
        self.time_ns = int(self.sim.time_ns)
        self._process_tick()

    def _process_tick(self) -> None:
        t = self.time_ns
        imu_new = self._read_sensors(t)
        self.health = self._health(t)
        self.commander.tick(t, self.health, self.land_det.landed)
        if imu_new:
            self._control(t)
        self._send_telemetry(t)

    def _read_sensors(self, t: int) -> bool:
        sim = self.sim
        est = self.est
        imu_new = False
        if t % HEADING_PERIOD_NS == 0:
            q = sim.true_state().quat_xyzw
            r = frames.quat_xyzw_to_matrix(q)
            yaw_ned = frames.yaw_enu_to_ned(math.atan2(r[1, 0], r[0, 0]))
            yaw_ned += float(self.rng.normal(0.0, self.cfg.heading_noise_rad))
            y = self._apply_failure(UNIT_MAG, np.array([yaw_ned]))
            if y is not None:
                est.heading(frames.wrap_pi(float(y[0])))
        s = sim.imu.sample()
        if s is not None:
            acc = self._apply_failure(UNIT_ACCEL, frames.flu_to_frd(s.accel_flu_mps2))
            gyr = self._apply_failure(UNIT_GYRO, frames.flu_to_frd(s.gyro_flu_radps))
            if acc is not None and gyr is not None:
                self.imu_frd = (acc, gyr)
                est.imu(t, acc, gyr)
                imu_new = True
        g = sim.gps.sample()
        if g is not None:
            pos = frames.enu_to_ned(np.asarray(g.position_enu_m, dtype=float) - self._origin_enu)
            vel = frames.enu_to_ned(g.velocity_enu_mps)
            pv = self._apply_failure(UNIT_GPS, np.concatenate([pos, vel]))
            if pv is not None:
                std = float(np.max(np.asarray(g.std_m, dtype=float)))
                est.position(t, pv[0:3], pv[3:6], std)
        b = sim.baro.sample()
        if b is not None:
            alt = self._apply_failure(UNIT_BARO, np.array([float(b.altitude_m) - self._origin_enu[2]]))
            if alt is not None:
                self.baro_alt_m = float(alt[0])
                est.baro(t, float(alt[0]))
        return imu_new

    def _apply_failure(self, unit: int, value: np.ndarray) -> np.ndarray | None:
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

    def _health(self, t: int) -> Health:
        est = self.est
        osig = self.offboard_last_ns is not None and (t - self.offboard_last_ns) <= int(
            self.params["COM_OF_LOSS_T"] * 1e9
        )
        att = est.attitude_ok(t)
        pos = est.local_position_valid(t)
        vel = pos and est.velocity_variance_ok()
        alt = est.altitude_valid(t)
        return Health(
            imu_ok=est.imu_ok(t),
            gps_ok=est.gps_ok(t),
            baro_ok=est.baro_ok(t),
            attitude_ok=att,
            local_position_ok=pos,
            velocity_ok=vel,
            altitude_ok=alt,
            converged=att and pos and vel and alt,
            offboard_signal=osig,
            offboard_kind=self.offboard_kind if osig else None,
        )

    # ------------------------------------------------------------------ control
    def _control(self, t: int) -> None:
        cm = self.commander
        est = self.est.out
        p = self.params
        if cm.mode != self._mode_seen:
            self._on_mode_change(cm.mode)
        if not cm.armed:
            self.motor_cmd = np.zeros(4)
            self.thrust = 0.0
            self.pos_ctl.reset()
            self.rate_ctl.reset()
            self.land_det.update(t, False, 0.0, self.hover_thrust, est, p, False)
            self._hold_pos = None
            self._att_sp = None
            self._last_ctrl_ns = t
            return
        dt = 0.004 if self._last_ctrl_ns is None else max(1e-4, (t - self._last_ctrl_ns) * 1e-9)
        self._last_ctrl_ns = t
        if cm.mode == "OFFBOARD" and self.offboard_kind in ("attitude", "rates"):
            self._control_attitude_offboard(t, dt)
            return
        # Position control runs at POS_CTL_PERIOD_NS (PX4's mc_pos_control runs on each
        # local-position update, ~50-100 Hz); attitude and rate control on every IMU sample.
        if self._att_sp is None or self._last_pos_ns is None or t - self._last_pos_ns >= POS_CTL_PERIOD_NS:
            pdt = 0.02 if self._last_pos_ns is None else max(1e-4, (t - self._last_pos_ns) * 1e-9)
            self._last_pos_ns = t
            sp, max_up = self._mode_setpoint(t)
            if self.land_det.landed and not self._wants_takeoff(sp, est):
                self.motor_cmd = np.full(4, IDLE_THRUST)
                self.thrust = IDLE_THRUST
                self.pos_ctl.reset()
                self.rate_ctl.reset()
                self.pos_ctl.pos_sp = sp.position.copy()
                self.land_det.update(t, True, 0.0, self.hover_thrust, est, p, False)
                self._att_sp = None
                return
            self._att_sp = self.pos_ctl.update(est, sp, p, pdt, est.yaw, max_up=max_up)
            self.yaw_sp = math.atan2(self._att_sp.R[1, 0], self._att_sp.R[0, 0])
        att_sp = self._att_sp
        rates_sp = self.att_ctl.update(est.R, att_sp, p, p["MPC_YAWRAUTO_MAX"])
        self.rates_sp = rates_sp
        torque = self.rate_ctl.update(est.rates_frd, rates_sp, p, dt, self.land_det.landed)
        u = self.mixer.mix(torque, att_sp.thrust)
        if self.failures.get(UNIT_MOTOR, F_OK) == F_OFF:
            inst = int(self._stuck.get(UNIT_MOTOR, 0))
            if inst == 0:
                u[:] = 0.0
            elif 1 <= inst <= 4:
                u[inst - 1] = 0.0
        if not np.all(np.isfinite(u)) or self.lockdown:
            u = np.zeros(4)
        self.motor_cmd = u
        self.thrust = att_sp.thrust
        was = self.land_det.landed
        self.land_det.update(t, True, att_sp.thrust, self.hover_thrust, est, p, True)
        self._landed_transition(t, was)

    def _control_attitude_offboard(self, t: int, dt: float) -> None:
        """Offboard attitude / body-rate control: the position controller is bypassed."""
        est = self.est.out
        p = self.params
        thrust = self.offboard_thrust
        self._att_sp = None
        if self.land_det.landed and thrust < 0.5 * self.hover_thrust:
            self.motor_cmd = np.full(4, IDLE_THRUST)
            self.thrust = IDLE_THRUST
            self.rate_ctl.reset()
            self.land_det.update(t, True, 0.0, self.hover_thrust, est, p, False)
            return
        if self.offboard_att is not None:
            rates_sp = self.att_ctl.update(est.R, self.offboard_att, p, p["MC_YAWRATE_MAX"])
        else:
            assert self.offboard_rates is not None
            lim = np.radians([p["MC_ROLLRATE_MAX"], p["MC_PITCHRATE_MAX"], p["MC_YAWRATE_MAX"]])
            rates_sp = np.clip(self.offboard_rates, -lim, lim)
        self.rates_sp = rates_sp
        torque = self.rate_ctl.update(est.rates_frd, rates_sp, p, dt, self.land_det.landed)
        u = self.mixer.mix(torque, thrust)
        self.motor_cmd = u if np.all(np.isfinite(u)) and not self.lockdown else np.zeros(4)
        self.thrust = thrust
        was = self.land_det.landed
        self.land_det.update(t, True, thrust, self.hover_thrust, est, p, True)
        self._landed_transition(t, was)

    def _landed_transition(self, t: int, was_landed: bool) -> None:
        now = self.land_det.landed
        if was_landed and not now:
            self._emit(t, "Takeoff detected", SEV_INFO)
        elif not was_landed and now and self.commander.armed:
            self._emit(t, "Landing detected", SEV_INFO)

    def _wants_takeoff(self, sp: Setpoint, est: Estimate) -> bool:
        z = float(est.position_ned[2])
        if math.isfinite(float(sp.position[2])) and float(sp.position[2]) < z - 0.3:
            return True
        if math.isfinite(float(sp.velocity[2])) and float(sp.velocity[2]) < -0.2:
            return True
        return math.isfinite(float(sp.acceleration[2])) and float(sp.acceleration[2]) < -0.5

    def _on_mode_change(self, mode: str) -> None:
        self._mode_seen = mode
        est = self.est.out
        self._hold_pos = est.position_ned.copy()
        self._hold_yaw = est.yaw
        self._rtl_phase = 0
        self.sp_type = None
        if mode == "AUTO.LOITER" and self._reposition is not None:
            self._hold_pos, ryaw = self._reposition
            if math.isfinite(ryaw):
                self._hold_yaw = ryaw
        self._reposition = None

    def _hold(self) -> tuple[np.ndarray, float]:
        if self._hold_pos is None:
            self._hold_pos = self.est.out.position_ned.copy()
            self._hold_yaw = self.est.out.yaw
        return self._hold_pos, self._hold_yaw

    def _mode_setpoint(self, t: int) -> tuple[Setpoint, float | None]:
        mode = self.commander.mode
        p = self.params
        est = self.est.out
        hold, hyaw = self._hold()
        sp = Setpoint(yaw=hyaw)
        self.sp_type = None
        if mode == "AUTO.LOITER":
            sp.position = hold.copy()
            return sp, None
        if mode == "AUTO.TAKEOFF":
            self.sp_type = "takeoff"
            target_d = self._takeoff_target_d()
            tko = self.commander.takeoff_target
            if tko is not None and tko.xy is not None:
                hold = np.array([tko.xy[0], tko.xy[1], hold[2]])
            if tko is not None and math.isfinite(tko.yaw):
                sp.yaw = tko.yaw
            sp.position = np.array([hold[0], hold[1], target_d])
            if abs(float(est.position_ned[2]) - target_d) < 0.2 and not self.land_det.landed:
                self._emit(t, "Takeoff complete", SEV_INFO)
                self.commander.set_mode_internal(t, "AUTO.LOITER", "takeoff complete")
                self._on_mode_change("AUTO.LOITER")
                self._hold_pos = np.array([hold[0], hold[1], target_d])
                self._hold_yaw = sp.yaw
            return sp, p["MPC_TKO_SPEED"]
        if mode == "AUTO.LAND":
            self.sp_type = "land"
            if self.health.local_position_ok:
                sp.position = np.array([hold[0], hold[1], math.nan])
            sp.velocity = np.array([math.nan, math.nan, p["MPC_LAND_SPEED"]])
            return sp, None
        if mode == "AUTO.RTL":
            return self._rtl_setpoint(t, sp), None
        if mode == "OFFBOARD" and self.offboard_sp is not None:
            o = self.offboard_sp
            out = Setpoint(o.position.copy(), o.velocity.copy(), o.acceleration.copy(), o.yaw, o.yawspeed)
            if not math.isfinite(out.yaw) and not math.isfinite(out.yawspeed):
                out.yaw = hyaw
            elif math.isfinite(out.yawspeed) and not math.isfinite(out.yaw):
                self._hold_yaw = frames.wrap_pi(est.yaw)
            return out, None
        sp.position = hold.copy()
        return sp, None

    def _takeoff_target_d(self) -> float:
        tko = self.commander.takeoff_target
        if tko is None:  # AUTO.TAKEOFF entered by DO_SET_MODE: MIS_TAKEOFF_ALT above where it started
            tko = self.commander.takeoff_target = self._takeoff_plan(math.nan, math.nan, math.nan, math.nan)
        return self.cfg.home_alt_m - tko.alt_amsl

    def rtl_return_alt_amsl(self) -> float:
        """PX4's return altitude (navigator/rtl.cpp, ``calculate_return_alt_from_cone_half_angle``).

        Within NAV_ACC_RAD of home: home + 2 x distance.  Within RTL_MIN_DIST: the lower of
        RTL_RETURN_ALT and the cone (distance / tan(RTL_CONE_ANG), the angle constrained to
        [1, 89] deg), but at least home + 2 x NAV_ACC_RAD.  Further out: RTL_RETURN_ALT.
        Never below the current altitude.
        """
        p = self.params
        est = self.est.out
        hn, he, hd = self.home_ned
        home_amsl = self.cfg.home_alt_m - hd
        cur_amsl = self.cfg.home_alt_m - float(est.position_ned[2])
        dist = math.hypot(float(est.position_ned[0]) - hn, float(est.position_ned[1]) - he)
        acc_rad = p["NAV_ACC_RAD"]
        ret = home_amsl + p["RTL_RETURN_ALT"]
        if dist <= acc_rad:
            ret = home_amsl + 2.0 * dist
        else:
            if dist <= p["RTL_MIN_DIST"]:
                cone = math.radians(min(max(p["RTL_CONE_ANG"], 1.0), 89.0))
                ret = min(home_amsl + dist / math.tan(cone), ret)
            ret = max(ret, home_amsl + 2.0 * acc_rad)
        return max(ret, cur_amsl)

    def _rtl_setpoint(self, t: int, sp: Setpoint) -> Setpoint:
        est = self.est.out
        hn, he, _hd = self.home_ned
        if self._rtl_phase == 0:
            if self.land_det.landed:
                # PX4 rtl.cpp on_activation: "For safety reasons don't go into RTL if landed."
                self._rtl_phase = 4
                self._hold_pos = est.position_ned.copy()
            else:
                ret_d = self.cfg.home_alt_m - self.rtl_return_alt_amsl()
                self._hold_pos = np.array([est.position_ned[0], est.position_ned[1], ret_d])
                self._rtl_phase = 1
        assert self._hold_pos is not None
        if self._rtl_phase == 1:
            sp.position = self._hold_pos.copy()
            if abs(float(est.position_ned[2]) - float(self._hold_pos[2])) < 0.5:
                self._hold_pos = np.array([hn, he, float(self._hold_pos[2])])
                self._rtl_phase = 2
        elif self._rtl_phase == 2:
            sp.position = self._hold_pos.copy()
            if float(np.linalg.norm(est.position_ned[0:2] - np.array([hn, he]))) < 1.0:
                self._rtl_phase = 3
        elif self._rtl_phase == 3:
            self.sp_type = "land"
            sp.position = np.array([hn, he, math.nan])
            sp.velocity = np.array([math.nan, math.nan, self.params["MPC_LAND_SPEED"]])
        else:  # landed when RTL started: stay on the ground
            sp.position = self._hold_pos.copy()
        return sp

    # ------------------------------------------------------------------ events / out
    def _emit(self, t: int, text: str, severity: int = SEV_INFO) -> None:
        self.events.append((t, text))
        if self.failures.get(UNIT_MAVLINK, F_OK) == F_OFF:
            return  # the link is "lost": events are recorded, not sent
        raw = text.encode("utf-8", errors="replace")
        if len(raw) <= 50:
            msgs = [M.MAVLink_statustext_message(severity, raw)]
        else:  # MAVLink 2 STATUSTEXT chunking (id != 0, chunk_seq), as PX4 sends long texts
            self._text_id = self._text_id % 65535 + 1
            msgs = [
                M.MAVLink_statustext_message(severity, raw[i : i + 50], self._text_id, k)
                for k, i in enumerate(range(0, len(raw), 50))
            ]
            if len(raw) % 50 == 0:  # the last chunk must end the text: an empty one does
                msgs.append(M.MAVLink_statustext_message(severity, b"", self._text_id, len(msgs)))
        for link in self.links.values():
            for msg in msgs:
                link.send(msg)

    def _record_out(self, buf: bytes) -> None:
        if self.tlog is not None:
            self.tlog.write(self.time_ns, buf)

    def _send_telemetry(self, t: int) -> None:
        if self.failures.get(UNIT_MAVLINK, F_OK) == F_OFF:
            return  # MAVLINK_SIGNAL failure: the vehicle goes silent (only INJECT_FAILURE is acked)
        cache: dict[str, MAVLink_message] = {}
        for name, link in self.links.items():
            for msg_name in self.schedules[name].due(t):
                msg = cache.get(msg_name)
                if msg is None:
                    builder = tm.BUILDERS.get(msg_name)
                    if builder is None:
                        continue
                    msg = builder(self)
                    cache[msg_name] = msg
                link.send(msg)

    def close(self) -> None:
        for link in self.links.values():
            link.close()
        if self.tlog is not None:
            self.tlog.close()

    # ------------------------------------------------------------------ input
    def service_links(self, names: list[str] | None = None) -> list[MAVLink_message]:
        """Read and handle all pending input on ``names`` (all links when None), now."""
        out: list[MAVLink_message] = []
        for name in names if names is not None else list(self.links):
            link = self.links.get(name)
            if link is None:
                raise LinkError(f"service_links: no link named {name!r}; links: {sorted(self.links)}")
            for data, addr in link.receive():
                # A UDP datagram carries whole packets: a torn packet must not swallow the
                # start of the next datagram, so each datagram is parsed on its own.
                if link.mav.buf_len() > 0:
                    self.counters["bad_data"] += 1
                link.mav.buf = bytearray()
                link.mav.buf_index = 0
                link.mav.expected_length = mavlink.HEADER_LEN_V1 + 2
                try:
                    msgs = link.mav.parse_buffer(data) or []
                except Exception:  # pymavlink should not raise with robust parsing; never crash
                    self.counters["parse_errors"] += 1
                    link.mav.buf = bytearray()
                    link.mav.buf_index = 0
                    continue
                for msg in msgs:
                    if self._accept(link, msg, addr):
                        out.append(msg)
        return out

    def _accept(self, link: UdpLink, msg: MAVLink_message, addr: tuple[str, int]) -> bool:
        c = self.counters
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            reason = str(getattr(msg, "reason", ""))
            data = bytes(getattr(msg, "data", b""))
            if "signature" in reason.lower():
                signed = len(data) > 2 and data[0] == 0xFD and bool(data[2] & 0x01)
                c["rejected_bad_signature" if signed else "rejected_unsigned"] += 1
            elif "CRC" in reason:
                c["bad_crc"] += 1
            else:
                c["bad_data"] += 1
            return False
        if mtype == "UNKNOWN" or msg.get_msgId() < 0:
            c["unknown_id"] += 1
            return False
        c["messages_received"] += 1
        # The first valid (and, with a key, signed) packet fixes the partner; later senders
        # are handled but never take the stream (PX4: set_client_source_initialized).
        if not link.partner_latched and (not link.signed or bool(getattr(msg, "_signed", False))):
            link.latch_partner(addr)
        if not link.mavlink2 and bytes(msg.get_msgbuf()[:1]) == b"\xfd":
            link.mavlink2 = True  # PX4 MAV_PROTO_VER 0: MAVLink 1 until a MAVLink 2 packet arrives
        if self.tlog is not None:
            self.tlog.write(self.time_ns, bytes(msg.get_msgbuf()))
        if self.failures.get(UNIT_MAVLINK, F_OK) == F_OFF and not (
            mtype in ("COMMAND_LONG", "COMMAND_INT") and int(getattr(msg, "command", 0)) == M.MAV_CMD_INJECT_FAILURE
        ):
            return True  # the link is "lost": the message is seen but has no effect
        if mtype not in ("COMMAND_LONG", "COMMAND_INT"):  # commands: evaluate_target_ok
            ts = getattr(msg, "target_system", None)
            if ts is not None and ts not in (0, self.cfg.system_id):
                c["other_target"] += 1
                return True
        try:
            self._handle(link, msg, mtype)
        except (ValueError, TypeError, OverflowError, struct.error):
            c["invalid_fields"] += 1
        return True

    def _handle(self, link: UdpLink, msg: MAVLink_message, mtype: str) -> None:
        if mtype in ("COMMAND_LONG", "COMMAND_INT"):
            self._handle_command(link, msg, mtype == "COMMAND_INT")
        elif mtype == "SET_POSITION_TARGET_LOCAL_NED":
            if self._target_component_ok(msg):
                self._handle_setpoint(msg)
        elif mtype == "SET_ATTITUDE_TARGET":
            if self._target_component_ok(msg):
                self._handle_attitude_target(msg)
        elif mtype == "SET_MODE":
            self._handle_set_mode_message(link, msg)
        elif mtype in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
            self.param_server.handle(link, msg, mtype)
        elif mtype == "TIMESYNC":
            if int(msg.tc1) == 0:
                link.send(M.MAVLink_timesync_message(self.time_ns, int(msg.ts1)))
        elif mtype in ("HEARTBEAT", "NAMED_VALUE_FLOAT", "STATUSTEXT", "SYSTEM_TIME", "PING", "MANUAL_CONTROL",
                       "RADIO_STATUS", "ADSB_VEHICLE", "COLLISION"):
            pass  # seen; nothing to do (no RC input is modelled)
        else:
            self.counters["unsupported_messages"] += 1

    def _target_component_ok(self, msg: MAVLink_message) -> bool:
        """PX4 handles a setpoint only for its component or MAV_COMP_ID_ALL (0)."""
        if int(msg.target_component) in (0, self.cfg.component_id):
            return True
        self.counters["other_target"] += 1
        return False

    # --- offboard setpoints
    def _handle_setpoint(self, msg: MAVLink_message) -> None:
        """SET_POSITION_TARGET_LOCAL_NED as PX4 decodes it (mavlink_receiver.cpp,
        ``handle_message_set_position_target_local_ned``): LOCAL_NED position / velocity /
        acceleration; BODY_NED velocity and acceleration only, rotated by the attitude, all
        velocity (acceleration) dropped when one of its axes is ignored; other frames refused
        with a STATUSTEXT; a setpoint with nothing in it is no offboard signal."""
        mask = int(msg.type_mask)
        frame = int(msg.coordinate_frame)
        t = self.time_ns
        if frame not in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_NED):
            self.counters["invalid_fields"] += 1
            self._emit(t, f"SET_POSITION_TARGET_LOCAL_NED coordinate frame {frame} unsupported", SEV_CRITICAL)
            return
        raw = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz, msg.afx, msg.afy, msg.afz)
        if any(not (mask & (1 << i)) and not math.isfinite(float(v)) for i, v in enumerate(raw)):
            self.counters["invalid_fields"] += 1  # a field the mask says is used is NaN/inf
            return
        yaw = float(msg.yaw) if not (mask & M.POSITION_TARGET_TYPEMASK_YAW_IGNORE) else math.nan
        yawrate = float(msg.yaw_rate) if not (mask & M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE) else math.nan
        if frame == M.MAV_FRAME_LOCAL_NED:
            pos = np.array([math.nan if mask & (1 << i) else float(raw[i]) for i in range(3)])
            vel = np.array([math.nan if mask & (1 << i) else float(raw[i]) for i in range(3, 6)])
            acc = np.array([math.nan if mask & (1 << i) else float(raw[i]) for i in range(6, 9)])
        else:
            R = self.est.out.R
            pos = np.full(3, math.nan)
            nan3 = np.full(3, math.nan)
            vel = nan3 if mask & 0b111000 else R @ np.array([float(v) for v in raw[3:6]])
            acc = nan3.copy() if mask & 0b111000000 else R @ np.array([float(v) for v in raw[6:9]])
        # Every field that is used must be in a sane range (the emulator drops such input).
        for arr, lim in ((pos, 1e5), (vel, 1e3), (acc, 1e3)):
            used = ~np.isnan(arr)
            if np.any(np.abs(arr[used]) > lim):
                self.counters["invalid_fields"] += 1
                return
        if (mask & M.POSITION_TARGET_TYPEMASK_YAW_IGNORE) == 0 and not (math.isfinite(yaw) and abs(yaw) <= 10.0):
            self.counters["invalid_fields"] += 1
            return
        if (mask & M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE) == 0 and not (math.isfinite(yawrate) and abs(yawrate) <= 50.0):
            self.counters["invalid_fields"] += 1
            return
        has_pos, has_vel, has_acc = (bool(np.any(~np.isnan(a))) for a in (pos, vel, acc))
        if has_acc and mask & M.POSITION_TARGET_TYPEMASK_FORCE_SET:
            self.counters["unsupported_messages"] += 1
            self._emit(t, "SET_POSITION_TARGET_LOCAL_NED force not supported", SEV_CRITICAL)
            return
        if not (has_pos or has_vel or has_acc):
            self.counters["invalid_fields"] += 1
            self._emit(t, "SET_POSITION_TARGET_LOCAL_NED invalid", SEV_CRITICAL)
            return
        if math.isfinite(yaw):
            yaw = frames.wrap_pi(yaw)
        self.offboard_sp = Setpoint(pos, vel, acc, yaw, yawrate)
        self.offboard_kind = "position" if has_pos else "velocity" if has_vel else "acceleration"
        self.offboard_last_ns = t
        self.health = self._health(t)

    def _handle_attitude_target(self, msg: MAVLink_message) -> None:
        """SET_ATTITUDE_TARGET (PX4 offboard attitude or body-rate control + thrust)."""
        mask = int(msg.type_mask)
        thrust = float(msg.thrust)
        if mask & M.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE or not (math.isfinite(thrust) and 0.0 <= thrust <= 1.0):
            self.counters["invalid_fields"] += 1  # the emulator needs a thrust in [0, 1]
            return
        rate_bits = (
            M.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE,
            M.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE,
            M.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE,
        )
        raw_rates = (float(msg.body_roll_rate), float(msg.body_pitch_rate), float(msg.body_yaw_rate))
        rates = np.array([0.0 if mask & b else r for r, b in zip(raw_rates, rate_bits, strict=True)])
        if not (np.all(np.isfinite(rates)) and np.all(np.abs(rates) <= 50.0)):
            self.counters["invalid_fields"] += 1
            return
        if mask & M.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE:
            self.offboard_att = None
            self.offboard_rates = rates
            self.offboard_kind = "rates"
        else:
            q = [float(v) for v in msg.q]
            n = math.sqrt(sum(v * v for v in q)) if all(math.isfinite(v) for v in q) else 0.0
            if not 0.5 < n < 1.5:
                self.counters["invalid_fields"] += 1
                return
            w, x, y, z = (v / n for v in q)
            R = frames.quat_xyzw_to_matrix([x, y, z, w])  # MAVLink q is body FRD -> NED, (w, x, y, z)
            self.offboard_att = AttitudeSetpoint(R=R, thrust=thrust, yawspeed_ff=float(rates[2]))
            self.offboard_rates = None
            self.offboard_kind = "attitude"
        self.offboard_thrust = thrust
        self.offboard_last_ns = self.time_ns
        self.health = self._health(self.time_ns)

    # --- commands
    def _ack(self, link: UdpLink, msg: MAVLink_message, result: int, command: int | None = None) -> None:
        link.send(
            M.MAVLink_command_ack_message(
                int(msg.command) if command is None else command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            )
        )

    def _target_ok(self, cmd: int, ts: int, tc: int) -> bool:
        """PX4 mavlink_receiver.cpp ``evaluate_target_ok``."""
        if cmd in (M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, M.MAV_CMD_REQUEST_PROTOCOL_VERSION):
            return ts in (0, self.cfg.system_id)  # broadcast, any component
        return ts == self.cfg.system_id and tc in (self.cfg.component_id, M.MAV_COMP_ID_ALL)

    def _handle_set_mode_message(self, link: UdpLink, msg: MAVLink_message) -> None:
        """SET_MODE: PX4 turns it into DO_SET_MODE (mavlink_receiver.cpp ``handle_message_set_mode``:
        param1 base_mode, param2 main mode, param3 sub mode of custom_mode) and the commander
        answers it with a COMMAND_ACK for DO_SET_MODE."""
        cm = int(msg.custom_mode)
        p = [float(int(msg.base_mode)), float((cm >> 16) & 0xFF), float((cm >> 24) & 0xFF), 0.0]
        t = self.time_ns
        self.health = self._health(t)
        self._ack(link, msg, self._set_mode_cmd(t, p, self.health), command=M.MAV_CMD_DO_SET_MODE)

    def _handle_command(self, link: UdpLink, msg: MAVLink_message, is_int: bool) -> None:
        cmd = int(msg.command)
        if not self._target_ok(cmd, int(msg.target_system), int(msg.target_component)):
            # PX4: "Reject alien commands" with FAILED (SITL links forward, but never saw that target).
            self.counters["other_target"] += 1
            self._ack(link, msg, FAILED)
            return
        p = [float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4)]
        if is_int:  # PX4 handle_message_command_int: x, y are degE7 (INT32_MAX: unset), z as is
            x, y = int(msg.x), int(msg.y)
            unset = x == 0x7FFFFFFF and y == 0x7FFFFFFF
            p5, p6 = (math.nan, math.nan) if unset else (x / 1e7, y / 1e7)
            p7 = float(msg.z)
            frame = int(msg.frame)
        else:
            p5, p6, p7 = float(msg.param5), float(msg.param6), float(msg.param7)
            frame = M.MAV_FRAME_GLOBAL
        if frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT) and math.isfinite(p7):
            p7 += self.cfg.home_alt_m - self.home_ned[2]  # relative to home -> AMSL
        t = self.time_ns
        self.health = self._health(t)
        h = self.health
        cm = self.commander
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            self._ack(link, msg, self._arm_disarm(t, p, h))
        elif cmd == M.MAV_CMD_NAV_TAKEOFF:
            self._ack(link, msg, cm.takeoff(t, h, self._takeoff_plan(p7, p[3], p5, p6)))
        elif cmd == M.MAV_CMD_NAV_LAND:
            res = cm.land(t, h)
            if res == ACCEPTED:
                self._emit(t, "Landing at current position", SEV_INFO)
            self._ack(link, msg, res)
        elif cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            res = cm.request_mode(t, "AUTO.RTL", h)
            if res == ACCEPTED:
                self._emit(t, "Returning to launch", SEV_INFO)
            self._ack(link, msg, res)
        elif cmd == M.MAV_CMD_DO_SET_MODE:
            self._ack(link, msg, self._set_mode_cmd(t, p, h))
        elif cmd == M.MAV_CMD_DO_REPOSITION:
            self._ack(link, msg, self._reposition_cmd(t, p, p5, p6, p7, h))
        elif cmd == M.MAV_CMD_DO_SET_HOME:
            self._ack(link, msg, self._set_home_cmd(p, p5, p6, p7))
        elif cmd == M.MAV_CMD_DO_FLIGHTTERMINATION:
            self._ack(link, msg, self._flight_termination(t, p[0]))
        elif cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            # PX4 MavlinkReceiver::set_message_interval: HEARTBEAT and unknown ids -> FAILED.
            mid = round(p[0]) if math.isfinite(p[0]) else -1
            name = tm.ID_TO_NAME.get(mid)
            if name is None or name not in tm.STREAMABLE or not math.isfinite(p[1]):
                self._ack(link, msg, FAILED)
                return
            self.schedules[link.name].set_interval_us(name, p[1], t)
            self._ack(link, msg, ACCEPTED)
        elif cmd == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            mid = round(p[0]) if math.isfinite(p[0]) else 0
            link.send(M.MAVLink_message_interval_message(mid & 0xFFFF, self._interval_us(link, mid)))
            self._ack(link, msg, ACCEPTED)
        elif cmd == M.MAV_CMD_REQUEST_MESSAGE:
            mid = round(p[0]) if math.isfinite(p[0]) else -1
            if mid == M.MAVLINK_MSG_ID_MESSAGE_INTERVAL:  # PX4: REQUEST_MESSAGE(MESSAGE_INTERVAL, id)
                req = round(p[1]) if math.isfinite(p[1]) else 0
                link.send(M.MAVLink_message_interval_message(req & 0xFFFF, self._interval_us(link, req)))
                self._ack(link, msg, ACCEPTED)
                return
            self._ack(link, msg, self._send_once(link, tm.ID_TO_NAME.get(mid)))
        elif cmd == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._ack(link, msg, self._send_once(link, "AUTOPILOT_VERSION"))
        elif cmd == M.MAV_CMD_REQUEST_PROTOCOL_VERSION:
            # PX4 Mavlink::send_protocol_version: sent as MAVLink 2 even while the link is on 1.
            link.send(tm.protocol_version(self, link.mavlink2), force_mavlink2=True)
            self._ack(link, msg, ACCEPTED)
        elif cmd == M.MAV_CMD_GET_HOME_POSITION:
            self._ack(link, msg, self._send_once(link, "HOME_POSITION"))
        elif cmd == M.MAV_CMD_INJECT_FAILURE:
            self._ack(link, msg, self._inject_failure(t, p))
        else:
            self.counters["unsupported_commands"] += 1
            self._ack(link, msg, UNSUPPORTED)

    def _send_once(self, link: UdpLink, name: str | None) -> int:
        """REQUEST_MESSAGE: PX4 sends the message, then ACKs (handle_request_message_command);
        an id it has no stream for is DENIED."""
        if name is None:
            return DENIED
        link.send(tm.BUILDERS[name](self))
        return ACCEPTED

    def _interval_us(self, link: UdpLink, mid: int) -> int:
        """PX4 get_message_interval: the stream's interval, 0 when it is not streamed."""
        name = tm.ID_TO_NAME.get(mid)
        iv = self.schedules[link.name].interval_ns.get(name) if name is not None else None
        return 0 if iv is None else iv // 1000

    def _arm_disarm(self, t: int, p: list[float], h: Health) -> int:
        """PX4 Commander::handle_command, VEHICLE_CMD_COMPONENT_ARM_DISARM: param1 rounded;
        21196 in param2 forces a disarm only (an external arm always runs the checks); a
        refused transition is TEMPORARILY_REJECTED."""
        cm = self.commander
        action = round(p[0]) if math.isfinite(p[0]) else -1
        if action not in (0, 1):
            self.counters["invalid_fields"] += 1
            self._emit(t, f"Unsupported ARM_DISARM param: {p[0]:.3f}", SEV_CRITICAL)
            return UNSUPPORTED
        forced = math.isfinite(p[1]) and round(p[1]) == FORCE_MAGIC
        if action == 1:
            was = cm.armed
            res = cm.arm(t, h, force=False)
            if res == ACCEPTED and not was:
                self._set_home()
            return res
        return cm.disarm(t, self.land_det.landed, forced)

    def _takeoff_plan(self, alt_amsl: float, yaw: float, lat: float, lon: float) -> TakeoffTarget:
        """PX4 navigator takeoff (navigator_main.cpp NAV_TAKEOFF, takeoff.cpp
        ``set_takeoff_position``): param7 AMSL; at least MIS_TAKEOFF_ALT above the current
        altitude (1.14); never down; param4 yaw; param5/6 lat/lon of the target."""
        t = self.time_ns
        tko_alt = self.params["MIS_TAKEOFF_ALT"]
        cur_amsl = self.cfg.home_alt_m - float(self.est.out.position_ned[2])
        min_amsl = cur_amsl + tko_alt
        if math.isfinite(alt_amsl):
            if alt_amsl < min_amsl:
                if alt_amsl < min_amsl - 0.1:
                    self._emit(t, f"Using minimum takeoff altitude: {tko_alt:.2f} m", SEV_CRITICAL)
                alt_amsl = min_amsl
        else:
            alt_amsl = min_amsl
            self._emit(t, f"Using minimum takeoff altitude: {tko_alt:.2f} m", SEV_INFO)
        if alt_amsl < cur_amsl:  # cannot happen with MIS_TAKEOFF_ALT >= 0; PX4 keeps the check
            alt_amsl = cur_amsl
            self._emit(t, "Already higher than takeoff altitude", SEV_CRITICAL)
        xy = None
        if math.isfinite(lat) and math.isfinite(lon) and abs(lat) <= 90 and abs(lon) <= 180:
            n, e = tm.geodetic_to_ne(lat, lon, self.cfg.home_lat_deg, self.cfg.home_lon_deg)
            xy = (n, e)
        return TakeoffTarget(alt_amsl, xy, frames.wrap_pi(yaw) if math.isfinite(yaw) else math.nan)

    def _set_mode_cmd(self, t: int, p: list[float], h: Health) -> int:
        """PX4 Commander::handle_command, VEHICLE_CMD_DO_SET_MODE."""
        if not all(math.isfinite(v) for v in p[0:3]):
            self.counters["invalid_fields"] += 1
            return DENIED
        base, main, sub = (int(v) & 0xFF for v in p[0:3])
        if base & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            if main == MainMode.AUTO:
                if sub == 0:
                    name: str | None = "AUTO.MISSION"
                elif sub in SET_MODE_AUTO_SUBS:
                    name = mode_from_ids(main, sub)
                else:
                    self._emit(t, "Unsupported auto mode", SEV_CRITICAL)
                    return TEMPORARILY_REJECTED
            else:
                name = mode_from_ids(main, 0)
        else:
            name = mode_from_base_mode(base)
        if name is None:
            return ACCEPTED  # PX4: no mode to change to, TRANSITION_NOT_CHANGED -> ACCEPTED
        res = self.commander.request_mode(t, name, h)
        if res == ACCEPTED and name == "AUTO.TAKEOFF":
            self.commander.takeoff_target = None
        return res

    def _reposition_cmd(self, t: int, p: list[float], lat: float, lon: float, alt: float, h: Health) -> int:
        """DO_REPOSITION (MAVSDK goto_location, QGC "Go to"): PX4's Commander switches to
        AUTO.LOITER when param2 has MAV_DO_REPOSITION_FLAGS_CHANGE_MODE; the navigator flies
        to param5/6/7 (current position / altitude where NaN), yaw param4, only while armed."""
        flags = int(p[1]) if math.isfinite(p[1]) else 0
        res = ACCEPTED
        if flags & M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE:
            res = self.commander.request_mode(t, "AUTO.LOITER", h)
        if res != ACCEPTED or not self.commander.armed:
            return res
        est = self.est.out
        n, e = float(est.position_ned[0]), float(est.position_ned[1])
        if math.isfinite(lat) and math.isfinite(lon) and abs(lat) <= 90 and abs(lon) <= 180:
            n, e = tm.geodetic_to_ne(lat, lon, self.cfg.home_lat_deg, self.cfg.home_lon_deg)
        d = self.cfg.home_alt_m - alt if math.isfinite(alt) else float(est.position_ned[2])
        target = np.array([n, e, d])
        if not np.all(np.abs(target) < 1e5):
            self.counters["invalid_fields"] += 1
            return DENIED
        yaw = frames.wrap_pi(p[3]) if math.isfinite(p[3]) else math.nan
        if self.commander.mode == "AUTO.LOITER":
            self._on_mode_change("AUTO.LOITER")
            self._hold_pos = target
            if math.isfinite(yaw):
                self._hold_yaw = yaw
        else:
            self._reposition = (target, yaw)
        return ACCEPTED

    def _set_home_cmd(self, p: list[float], lat: float, lon: float, alt: float) -> int:
        """DO_SET_HOME (PX4 Commander): param1 1 = here; else param5/6/7 lat/lon/alt AMSL
        (DENIED when not finite)."""
        if math.isfinite(p[0]) and p[0] > 0.5:
            self._set_home()
            return ACCEPTED
        if not (math.isfinite(lat) and math.isfinite(lon) and math.isfinite(alt) and abs(lat) <= 90 and abs(lon) <= 180):
            return DENIED
        n, e = tm.geodetic_to_ne(lat, lon, self.cfg.home_lat_deg, self.cfg.home_lon_deg)
        d = self.cfg.home_alt_m - alt
        if not all(abs(v) < 1e6 for v in (n, e, d)):
            return DENIED
        self._set_home((n, e, d))
        return ACCEPTED

    def _flight_termination(self, t: int, p1: float) -> int:
        """DO_FLIGHTTERMINATION (PX4 Commander): > 1.5 lockdown (motors off, test), > 0.5
        terminate, else clear both; always ACCEPTED."""
        if not math.isfinite(p1):
            self.counters["invalid_fields"] += 1
            return DENIED
        if p1 > 1.5:
            if not self.lockdown:
                self._emit(t, "Lockdown: motors off", SEV_CRITICAL)
            self.lockdown = True
        elif p1 > 0.5:
            if not self.commander.terminated:
                self.commander.terminate(t, "commanded")
        else:
            self.lockdown = False
            self.commander.clear_termination(t)
        return ACCEPTED

    def _set_home(self, ned: tuple[float, float, float] | None = None) -> None:
        if ned is None:
            p = self.est.out.position_ned
            ned = (float(p[0]), float(p[1]), float(p[2]))
        self.home_ned = ned
        if self.failures.get(UNIT_MAVLINK, F_OK) != F_OFF:
            msg = tm.home_position(self)  # PX4 publishes HOME_POSITION when home changes
            for link in self.links.values():
                link.send(msg)

    def _inject_failure(self, t: int, p: list[float]) -> int:
        if self.params["SYS_FAILURE_EN"] != 1:
            self._emit(t, "Failure injection disabled (SYS_FAILURE_EN)", SEV_WARNING)
            return DENIED
        if not all(math.isfinite(v) for v in p[0:2]):
            self.counters["invalid_fields"] += 1
            return DENIED
        unit, ftype = int(p[0]), int(p[1])
        inst = p[2] if math.isfinite(p[2]) else 0.0
        handler = self._failure_handlers.get(unit)
        if handler is not None:
            try:
                ok = bool(handler(unit, ftype, inst))
            except Exception as exc:  # a handler bug must not take the autopilot down
                self._emit(t, f"Failure injection unit {unit} failed: {exc}", SEV_CRITICAL)
                return FAILED
            if ok:
                self._emit(t, f"Failure injected: unit {unit} type {ftype}", SEV_WARNING)
            return ACCEPTED if ok else UNSUPPORTED
        supported = {
            UNIT_GYRO: (F_OK, F_OFF, F_STUCK, F_GARBAGE),
            UNIT_ACCEL: (F_OK, F_OFF, F_STUCK, F_GARBAGE),
            UNIT_MAG: (F_OK, F_OFF, F_STUCK, F_GARBAGE),
            UNIT_BARO: (F_OK, F_OFF, F_STUCK, F_GARBAGE),
            UNIT_GPS: (F_OK, F_OFF, F_STUCK, F_GARBAGE),
            UNIT_MOTOR: (F_OK, F_OFF),
            UNIT_MAVLINK: (F_OK, F_OFF),
        }
        if unit not in supported or ftype not in supported[unit]:
            self._emit(t, f"Failure unit {unit} type {ftype} unsupported", SEV_WARNING)
            return UNSUPPORTED
        if ftype == F_OK:
            self.failures.pop(unit, None)
            self._emit(t, f"Failure cleared: unit {unit}", SEV_INFO)
        else:
            self.failures[unit] = ftype
            if unit == UNIT_MOTOR:
                self._stuck[UNIT_MOTOR] = inst
            self._emit(t, f"Failure injected: unit {unit} type {ftype}", SEV_WARNING)
        return ACCEPTED
