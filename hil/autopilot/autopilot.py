"""The PX4-SITL-like autopilot: sensors -> EKF -> commander -> controllers -> mixer -> sim.

Lockstep contract (for the runner): ``step()`` advances physics by one tick with the motor
commands computed at the previous tick, then reads the sensors due at the new sim time,
runs the estimator, the commander and the controllers, and sends the telemetry due at the
new time.  ``step()`` never reads the links: MAVLink input takes effect only when
``service_links()`` is called, at the sim time of that call.

The parts follow PX4's modules: ``receiver.MavlinkReceiver`` (mavlink_receiver.cpp:
dispatch, targeting, signing, partner), ``paramserver.ParamServer`` (mavlink_parameters.cpp),
``commander.Commander`` (arming, modes, failsafes), ``navigator.Navigator`` (takeoff, land,
RTL, hold, reposition), ``failure.FailureInjector`` (MAV_CMD_INJECT_FAILURE), the estimator
and the control cascade.  This class owns them, runs the tick, and streams telemetry.
"""

from __future__ import annotations

import math
import time

import numpy as np
from pymavlink.dialects.v20 import common as mavlink
from pymavlink.dialects.v20.common import MAVLink_message

from hil.autopilot import telemetry as tm
from hil.autopilot.commander import SEV_INFO, Commander, Health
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
from hil.autopilot.estimator import Estimate, Estimator
from hil.autopilot.failure import (
    UNIT_ACCEL,
    UNIT_BARO,
    UNIT_GPS,
    UNIT_GYRO,
    UNIT_MAG,
    FailureHandler,
    FailureInjector,
)
from hil.autopilot.link import UdpLink
from hil.autopilot.navigator import Navigator
from hil.autopilot.params import Params
from hil.autopilot.paramserver import ParamServer
from hil.autopilot.receiver import MavlinkReceiver, OffboardState
from hil.autopilot.simulator import SimulatorLike
from hil.autopilot.tlog import TlogWriter
from vehicle import frames

M = mavlink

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
    """One emulated PX4 vehicle flying a simulation.

    Owns its parameters, MAVLink links, estimator, commander, navigator, failure injector,
    control cascade, mixer and tlog, and the sim time it last stepped to. It acts on the
    simulation only through ``step()`` (motor commands, then one physics tick) and reads it
    only through ``SimulatorLike``; it never reads its links inside ``step()`` (the runner
    decides when MAVLink input takes effect, with ``service_links()``) and knows nothing of
    cameras, frames or the stack.
    """

    def __init__(self, sim: SimulatorLike, config: AutopilotConfig, seed: int) -> None:
        self.sim = sim
        self.cfg = config
        self.params = Params(config.params)
        self.rng = np.random.default_rng(seed)
        self.events: list[tuple[int, str]] = []
        self.counters: dict[str, int] = dict.fromkeys(COUNTER_NAMES, 0)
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
        self.commander = Commander(self.params, config.boot_mode, self.emit)
        self.navigator = Navigator(config, self.params, self.commander, self.emit)
        self.failure = FailureInjector(self.params, self.rng, self.emit)
        self.param_server = ParamServer(
            self.params, config.system_id, config.component_id, lambda text, sev: self.emit(self.time_ns, text, sev),
            self.counters,
        )
        self.receiver = MavlinkReceiver(self)
        self.offboard = OffboardState()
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
        self.imu_frd: tuple[np.ndarray, np.ndarray] | None = None  # newest (accel, gyro) the EKF used
        self.baro_alt_m = 0.0  # newest baro altitude above the origin the EKF used

        # Local NED origin: where the vehicle is when the autopilot starts (as PX4's EKF
        # origin is where it initialises); home is set there too and again at arming.
        st = sim.true_state()
        self.origin_enu = np.asarray(st.position_enu_m, dtype=float).copy()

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

    @property
    def home_ned(self) -> tuple[float, float, float]:
        return self.navigator.home_ned

    @property
    def sp_type(self) -> str | None:
        """The navigator's setpoint type ("takeoff", "land" or None), for EXTENDED_SYS_STATE."""
        return self.navigator.sp_type

    @property
    def lockdown(self) -> bool:
        return self.commander.lockdown

    @property
    def failures(self) -> dict[int, int]:
        """Active injected failures: unit -> MAV failure type."""
        return self.failure.failures

    # the newest offboard input (read-only views; the receiver writes ``offboard``)
    @property
    def offboard_sp(self) -> Setpoint | None:
        return self.offboard.sp

    @property
    def offboard_att(self) -> AttitudeSetpoint | None:
        return self.offboard.att

    @property
    def offboard_kind(self) -> str | None:
        return self.offboard.kind

    @property
    def offboard_last_ns(self) -> int | None:
        return self.offboard.last_ns

    def rtl_return_alt_amsl(self) -> float:
        """The altitude AUTO.RTL would return at from here (navigator/rtl.cpp cone rule)."""
        return self.navigator.rtl_return_alt_amsl(self.est.out)

    def register_failure_unit(self, unit: int, handler: FailureHandler) -> None:
        """MAV_CMD_INJECT_FAILURE for ``unit`` calls ``handler(unit, failure_type, param3)``."""
        self.failure.register(unit, handler)

    def refresh_health(self) -> Health:
        """Recompute the health the commander sees, now (after new input)."""
        self.health = self._health(self.time_ns)
        return self.health

    def set_home(self, ned: tuple[float, float, float] | None = None) -> None:
        """Home here (None) or at ``ned``; HOME_POSITION goes out on every link, as PX4 does."""
        if ned is None:
            p = self.est.out.position_ned
            ned = (float(p[0]), float(p[1]), float(p[2]))
        self.navigator.home_ned = ned
        if not self.failure.mavlink_silent:
            msg = tm.home_position(self)
            for link in self.links.values():
                link.send(msg)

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
        fi = self.failure
        imu_new = False
        if t % HEADING_PERIOD_NS == 0:
            q = sim.true_state().quat_xyzw
            r = frames.quat_xyzw_to_matrix(q)
            yaw_ned = frames.yaw_enu_to_ned(math.atan2(r[1, 0], r[0, 0]))
            yaw_ned += float(self.rng.normal(0.0, self.cfg.heading_noise_rad))
            y = fi.apply(UNIT_MAG, np.array([yaw_ned]))
            if y is not None:
                est.heading(frames.wrap_pi(float(y[0])))
        s = sim.imu.sample()
        if s is not None:
            acc = fi.apply(UNIT_ACCEL, frames.flu_to_frd(s.accel_flu_mps2))
            gyr = fi.apply(UNIT_GYRO, frames.flu_to_frd(s.gyro_flu_radps))
            if acc is not None and gyr is not None:
                self.imu_frd = (acc, gyr)
                est.imu(t, acc, gyr)
                imu_new = True
        g = sim.gps.sample()
        if g is not None:
            pos = frames.enu_to_ned(np.asarray(g.position_enu_m, dtype=float) - self.origin_enu)
            vel = frames.enu_to_ned(g.velocity_enu_mps)
            pv = fi.apply(UNIT_GPS, np.concatenate([pos, vel]))
            if pv is not None:
                std = float(np.max(np.asarray(g.std_m, dtype=float)))
                est.position(t, pv[0:3], pv[3:6], std)
        b = sim.baro.sample()
        if b is not None:
            alt = fi.apply(UNIT_BARO, np.array([float(b.altitude_m) - self.origin_enu[2]]))
            if alt is not None:
                self.baro_alt_m = float(alt[0])
                est.baro(t, float(alt[0]))
        return imu_new

    def _health(self, t: int) -> Health:
        est = self.est
        last = self.offboard.last_ns
        osig = last is not None and (t - last) <= int(self.params["COM_OF_LOSS_T"] * 1e9)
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
            offboard_kind=self.offboard.kind if osig else None,
        )

    # ------------------------------------------------------------------ control
    def _control(self, t: int) -> None:
        cm = self.commander
        est = self.est.out
        p = self.params
        self.navigator.follow_mode(est)
        if not cm.armed:
            self.motor_cmd = np.zeros(4)
            self.thrust = 0.0
            self.pos_ctl.reset()
            self.rate_ctl.reset()
            self.land_det.update(t, False, 0.0, self.hover_thrust, est, p, False)
            self.navigator.forget_hold()
            self._att_sp = None
            self._last_ctrl_ns = t
            return
        dt = 0.004 if self._last_ctrl_ns is None else max(1e-4, (t - self._last_ctrl_ns) * 1e-9)
        self._last_ctrl_ns = t
        if cm.mode == "OFFBOARD" and self.offboard.kind in ("attitude", "rates"):
            self._control_attitude_offboard(t, dt)
            return
        # Position control runs at POS_CTL_PERIOD_NS (PX4's mc_pos_control runs on each
        # local-position update, ~50-100 Hz); attitude and rate control on every IMU sample.
        if self._att_sp is None or self._last_pos_ns is None or t - self._last_pos_ns >= POS_CTL_PERIOD_NS:
            pdt = 0.02 if self._last_pos_ns is None else max(1e-4, (t - self._last_pos_ns) * 1e-9)
            self._last_pos_ns = t
            sp, max_up = self.navigator.setpoint(t, est, self.land_det.landed, self.health.local_position_ok,
                                                 self.offboard.sp)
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
        u = self.failure.apply_motors(self.mixer.mix(torque, att_sp.thrust))
        if not np.all(np.isfinite(u)) or cm.lockdown:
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
        off = self.offboard
        thrust = off.thrust
        self._att_sp = None
        if self.land_det.landed and thrust < 0.5 * self.hover_thrust:
            self.motor_cmd = np.full(4, IDLE_THRUST)
            self.thrust = IDLE_THRUST
            self.rate_ctl.reset()
            self.land_det.update(t, True, 0.0, self.hover_thrust, est, p, False)
            return
        if off.att is not None:
            rates_sp = self.att_ctl.update(est.R, off.att, p, p["MC_YAWRATE_MAX"])
        else:
            assert off.rates is not None
            lim = np.radians([p["MC_ROLLRATE_MAX"], p["MC_PITCHRATE_MAX"], p["MC_YAWRATE_MAX"]])
            rates_sp = np.clip(off.rates, -lim, lim)
        self.rates_sp = rates_sp
        torque = self.rate_ctl.update(est.rates_frd, rates_sp, p, dt, self.land_det.landed)
        u = self.mixer.mix(torque, thrust)
        self.motor_cmd = u if np.all(np.isfinite(u)) and not self.commander.lockdown else np.zeros(4)
        self.thrust = thrust
        was = self.land_det.landed
        self.land_det.update(t, True, thrust, self.hover_thrust, est, p, True)
        self._landed_transition(t, was)

    def _landed_transition(self, t: int, was_landed: bool) -> None:
        now = self.land_det.landed
        if was_landed and not now:
            self.emit(t, "Takeoff detected", SEV_INFO)
        elif not was_landed and now and self.commander.armed:
            self.emit(t, "Landing detected", SEV_INFO)

    def _wants_takeoff(self, sp: Setpoint, est: Estimate) -> bool:
        z = float(est.position_ned[2])
        if math.isfinite(float(sp.position[2])) and float(sp.position[2]) < z - 0.3:
            return True
        if math.isfinite(float(sp.velocity[2])) and float(sp.velocity[2]) < -0.2:
            return True
        return math.isfinite(float(sp.acceleration[2])) and float(sp.acceleration[2]) < -0.5

    # ------------------------------------------------------------------ events / out
    def emit(self, t: int, text: str, severity: int = SEV_INFO) -> None:
        """An event: recorded, and sent as STATUSTEXT on every link (chunked when long)."""
        self.events.append((t, text))
        if self.failure.mavlink_silent:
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
        if self.failure.mavlink_silent:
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
        return self.receiver.service(names)
