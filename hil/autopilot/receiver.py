"""MAVLink receiver: what PX4's src/modules/mavlink/mavlink_receiver.cpp does for the
emulator.  Parses each datagram on its own, counts bad input, fixes the UDP partner once,
applies signing and targeting (``evaluate_target_ok``), decodes offboard setpoints, answers
the link-level commands (message intervals, REQUEST_MESSAGE, protocol version, home
position) and hands the rest to the commander, the navigator, the parameter server and
failure injection through their public methods."""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from pymavlink.dialects.v20 import common as mavlink
from pymavlink.dialects.v20.common import MAVLink_message

from hil.autopilot import telemetry as tm
from hil.autopilot.commander import (
    ACCEPTED,
    DENIED,
    FAILED,
    SEV_CRITICAL,
    SEV_INFO,
    UNSUPPORTED,
    Health,
)
from hil.autopilot.control import AttitudeSetpoint, Setpoint
from hil.autopilot.errors import LinkError
from hil.autopilot.link import UdpLink
from vehicle import frames

if TYPE_CHECKING:
    from hil.autopilot.autopilot import Autopilot

M = mavlink


@dataclass
class OffboardState:
    """The newest offboard input (PX4: offboard_control_mode + trajectory_setpoint /
    vehicle_attitude_setpoint / vehicle_rates_setpoint)."""

    sp: Setpoint | None = None
    att: AttitudeSetpoint | None = None
    rates: np.ndarray | None = None
    thrust: float = 0.0
    kind: str | None = None  # "position", "velocity", "acceleration", "attitude", "rates"
    last_ns: int | None = None


@dataclass(frozen=True)
class CommandArgs:
    """A command's parameters as PX4 reads them: param1-4, then x/y/z (param5-7; for
    COMMAND_INT degrees from degE7, NaN when unset; altitude AMSL), at sim time ``t``."""

    t: int
    p: list[float]
    p5: float
    p6: float
    p7: float
    health: Health


class MavlinkReceiver:
    def __init__(self, ap: Autopilot) -> None:
        self.ap = ap

    def service(self, names: list[str] | None = None) -> list[MAVLink_message]:
        """Read and handle all pending input on ``names`` (all links when None), now."""
        out: list[MAVLink_message] = []
        for name in names if names is not None else list(self.ap.links):
            link = self.ap.links.get(name)
            if link is None:
                raise LinkError(f"service_links: no link named {name!r}; links: {sorted(self.ap.links)}")
            for data, addr in link.receive():
                # A UDP datagram carries whole packets: a torn packet must not swallow the
                # start of the next datagram, so each datagram is parsed on its own.
                if link.mav.buf_len() > 0:
                    self.ap.counters["bad_data"] += 1
                link.mav.buf = bytearray()
                link.mav.buf_index = 0
                link.mav.expected_length = mavlink.HEADER_LEN_V1 + 2
                try:
                    msgs = link.mav.parse_buffer(data) or []
                except Exception:  # pymavlink should not raise with robust parsing; never crash
                    self.ap.counters["parse_errors"] += 1
                    link.mav.buf = bytearray()
                    link.mav.buf_index = 0
                    continue
                for msg in msgs:
                    if self._accept(link, msg, addr):
                        out.append(msg)
        return out

    def _accept(self, link: UdpLink, msg: MAVLink_message, addr: tuple[str, int]) -> bool:
        c = self.ap.counters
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
        if self.ap.tlog is not None:
            self.ap.tlog.write(self.ap.time_ns, bytes(msg.get_msgbuf()))
        if self.ap.failure.mavlink_silent and not (
            mtype in ("COMMAND_LONG", "COMMAND_INT") and int(getattr(msg, "command", 0)) == M.MAV_CMD_INJECT_FAILURE
        ):
            return True  # the link is "lost": the message is seen but has no effect
        if mtype not in ("COMMAND_LONG", "COMMAND_INT"):  # commands: evaluate_target_ok
            ts = getattr(msg, "target_system", None)
            if ts is not None and ts not in (0, self.ap.cfg.system_id):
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
            self.ap.param_server.handle(link, msg, mtype)
        elif mtype == "TIMESYNC":
            if int(msg.tc1) == 0:
                link.send(M.MAVLink_timesync_message(self.ap.time_ns, int(msg.ts1)))
        elif mtype in ("HEARTBEAT", "NAMED_VALUE_FLOAT", "STATUSTEXT", "SYSTEM_TIME", "PING", "MANUAL_CONTROL",
                       "RADIO_STATUS", "ADSB_VEHICLE", "COLLISION"):
            pass  # seen; nothing to do (no RC input is modelled)
        else:
            self.ap.counters["unsupported_messages"] += 1

    def _target_component_ok(self, msg: MAVLink_message) -> bool:
        """PX4 handles a setpoint only for its component or MAV_COMP_ID_ALL (0)."""
        if int(msg.target_component) in (0, self.ap.cfg.component_id):
            return True
        self.ap.counters["other_target"] += 1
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
        t = self.ap.time_ns
        if frame not in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_NED):
            self.ap.counters["invalid_fields"] += 1
            self.ap.emit(t, f"SET_POSITION_TARGET_LOCAL_NED coordinate frame {frame} unsupported", SEV_CRITICAL)
            return
        raw = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz, msg.afx, msg.afy, msg.afz)
        if any(not (mask & (1 << i)) and not math.isfinite(float(v)) for i, v in enumerate(raw)):
            self.ap.counters["invalid_fields"] += 1  # a field the mask says is used is NaN/inf
            return
        yaw = float(msg.yaw) if not (mask & M.POSITION_TARGET_TYPEMASK_YAW_IGNORE) else math.nan
        yawrate = float(msg.yaw_rate) if not (mask & M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE) else math.nan
        if frame == M.MAV_FRAME_LOCAL_NED:
            pos = np.array([math.nan if mask & (1 << i) else float(raw[i]) for i in range(3)])
            vel = np.array([math.nan if mask & (1 << i) else float(raw[i]) for i in range(3, 6)])
            acc = np.array([math.nan if mask & (1 << i) else float(raw[i]) for i in range(6, 9)])
        else:
            R = self.ap.estimate.R
            pos = np.full(3, math.nan)
            nan3 = np.full(3, math.nan)
            vel = nan3 if mask & 0b111000 else R @ np.array([float(v) for v in raw[3:6]])
            acc = nan3.copy() if mask & 0b111000000 else R @ np.array([float(v) for v in raw[6:9]])
        # Every field that is used must be in a sane range (the emulator drops such input).
        for arr, lim in ((pos, 1e5), (vel, 1e3), (acc, 1e3)):
            used = ~np.isnan(arr)
            if np.any(np.abs(arr[used]) > lim):
                self.ap.counters["invalid_fields"] += 1
                return
        if (mask & M.POSITION_TARGET_TYPEMASK_YAW_IGNORE) == 0 and not (math.isfinite(yaw) and abs(yaw) <= 10.0):
            self.ap.counters["invalid_fields"] += 1
            return
        if (mask & M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE) == 0 and not (math.isfinite(yawrate) and abs(yawrate) <= 50.0):
            self.ap.counters["invalid_fields"] += 1
            return
        has_pos, has_vel, has_acc = (bool(np.any(~np.isnan(a))) for a in (pos, vel, acc))
        if has_acc and mask & M.POSITION_TARGET_TYPEMASK_FORCE_SET:
            self.ap.counters["unsupported_messages"] += 1
            self.ap.emit(t, "SET_POSITION_TARGET_LOCAL_NED force not supported", SEV_CRITICAL)
            return
        if not (has_pos or has_vel or has_acc):
            self.ap.counters["invalid_fields"] += 1
            self.ap.emit(t, "SET_POSITION_TARGET_LOCAL_NED invalid", SEV_CRITICAL)
            return
        if math.isfinite(yaw):
            yaw = frames.wrap_pi(yaw)
        off = self.ap.offboard
        off.sp = Setpoint(pos, vel, acc, yaw, yawrate)
        off.kind = "position" if has_pos else "velocity" if has_vel else "acceleration"
        off.last_ns = t
        self.ap.refresh_health()

    def _handle_attitude_target(self, msg: MAVLink_message) -> None:
        """SET_ATTITUDE_TARGET (PX4 offboard attitude or body-rate control + thrust)."""
        mask = int(msg.type_mask)
        thrust = float(msg.thrust)
        if mask & M.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE or not (math.isfinite(thrust) and 0.0 <= thrust <= 1.0):
            self.ap.counters["invalid_fields"] += 1  # the emulator needs a thrust in [0, 1]
            return
        rate_bits = (
            M.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE,
            M.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE,
            M.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE,
        )
        raw_rates = (float(msg.body_roll_rate), float(msg.body_pitch_rate), float(msg.body_yaw_rate))
        rates = np.array([0.0 if mask & b else r for r, b in zip(raw_rates, rate_bits, strict=True)])
        if not (np.all(np.isfinite(rates)) and np.all(np.abs(rates) <= 50.0)):
            self.ap.counters["invalid_fields"] += 1
            return
        off = self.ap.offboard
        if mask & M.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE:
            off.att = None
            off.rates = rates
            off.kind = "rates"
        else:
            q = [float(v) for v in msg.q]
            n = math.sqrt(sum(v * v for v in q)) if all(math.isfinite(v) for v in q) else 0.0
            if not 0.5 < n < 1.5:
                self.ap.counters["invalid_fields"] += 1
                return
            w, x, y, z = (v / n for v in q)
            R = frames.quat_xyzw_to_matrix([x, y, z, w])  # MAVLink q is body FRD -> NED, (w, x, y, z)
            off.att = AttitudeSetpoint(R=R, thrust=thrust, yawspeed_ff=float(rates[2]))
            off.rates = None
            off.kind = "attitude"
        off.thrust = thrust
        off.last_ns = self.ap.time_ns
        self.ap.refresh_health()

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
            return ts in (0, self.ap.cfg.system_id)  # broadcast, any component
        return ts == self.ap.cfg.system_id and tc in (self.ap.cfg.component_id, M.MAV_COMP_ID_ALL)

    def _handle_set_mode_message(self, link: UdpLink, msg: MAVLink_message) -> None:
        """SET_MODE: PX4 turns it into DO_SET_MODE (mavlink_receiver.cpp ``handle_message_set_mode``:
        param1 base_mode, param2 main mode, param3 sub mode of custom_mode) and the commander
        answers it with a COMMAND_ACK for DO_SET_MODE."""
        cm = int(msg.custom_mode)
        p = [float(int(msg.base_mode)), float((cm >> 16) & 0xFF), float((cm >> 24) & 0xFF), 0.0]
        t = self.ap.time_ns
        self._ack(link, msg, self._set_mode(t, p, self.ap.refresh_health()), command=M.MAV_CMD_DO_SET_MODE)

    def _handle_command(self, link: UdpLink, msg: MAVLink_message, is_int: bool) -> None:
        cmd = int(msg.command)
        if not self._target_ok(cmd, int(msg.target_system), int(msg.target_component)):
            # PX4: "Reject alien commands" with FAILED (SITL links forward, but never saw that target).
            self.ap.counters["other_target"] += 1
            self._ack(link, msg, FAILED)
            return
        args = self._command_args(msg, is_int)
        handler = _COMMAND_HANDLERS.get(cmd)
        if handler is None:
            self.ap.counters["unsupported_commands"] += 1
            self._ack(link, msg, UNSUPPORTED)
            return
        self._ack(link, msg, handler(self, link, args))

    def _command_args(self, msg: MAVLink_message, is_int: bool) -> CommandArgs:
        """COMMAND_LONG / COMMAND_INT parameters as PX4 reads them, at the current sim time."""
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
            p7 += self.ap.cfg.home_alt_m - self.ap.home_ned[2]  # relative to home -> AMSL
        return CommandArgs(self.ap.time_ns, p, p5, p6, p7, self.ap.refresh_health())

    # One handler per command: each returns the MAV_RESULT the command is acknowledged with.
    def _cmd_arm_disarm(self, link: UdpLink, a: CommandArgs) -> int:
        return self._arm_disarm(a.t, a.p, a.health)

    def _cmd_takeoff(self, link: UdpLink, a: CommandArgs) -> int:
        plan = self.ap.navigator.takeoff_plan(a.t, self.ap.estimate, a.p7, a.p[3], a.p5, a.p6)
        return self.ap.commander.takeoff(a.t, a.health, plan)

    def _cmd_land(self, link: UdpLink, a: CommandArgs) -> int:
        res = self.ap.commander.land(a.t, a.health)
        if res == ACCEPTED:
            self.ap.emit(a.t, "Landing at current position", SEV_INFO)
        return res

    def _cmd_return_to_launch(self, link: UdpLink, a: CommandArgs) -> int:
        res = self.ap.commander.request_mode(a.t, "AUTO.RTL", a.health)
        if res == ACCEPTED:
            self.ap.emit(a.t, "Returning to launch", SEV_INFO)
        return res

    def _cmd_set_mode(self, link: UdpLink, a: CommandArgs) -> int:
        return self._set_mode(a.t, a.p, a.health)

    def _cmd_reposition(self, link: UdpLink, a: CommandArgs) -> int:
        return self._reposition(a.t, a.p, a.p5, a.p6, a.p7, a.health)

    def _cmd_set_home(self, link: UdpLink, a: CommandArgs) -> int:
        return self._set_home(a.p, a.p5, a.p6, a.p7)

    def _cmd_flight_termination(self, link: UdpLink, a: CommandArgs) -> int:
        return self._termination(a.t, a.p[0])

    def _cmd_set_message_interval(self, link: UdpLink, a: CommandArgs) -> int:
        # PX4 MavlinkReceiver::set_message_interval: HEARTBEAT and unknown ids -> FAILED.
        mid = round(a.p[0]) if math.isfinite(a.p[0]) else -1
        name = tm.ID_TO_NAME.get(mid)
        if name is None or name not in tm.STREAMABLE or not math.isfinite(a.p[1]):
            return FAILED
        self.ap.schedules[link.name].set_interval_us(name, a.p[1], a.t)
        return ACCEPTED

    def _cmd_get_message_interval(self, link: UdpLink, a: CommandArgs) -> int:
        mid = round(a.p[0]) if math.isfinite(a.p[0]) else 0
        link.send(M.MAVLink_message_interval_message(mid & 0xFFFF, self._interval_us(link, mid)))
        return ACCEPTED

    def _cmd_request_message(self, link: UdpLink, a: CommandArgs) -> int:
        mid = round(a.p[0]) if math.isfinite(a.p[0]) else -1
        if mid == M.MAVLINK_MSG_ID_MESSAGE_INTERVAL:  # PX4: REQUEST_MESSAGE(MESSAGE_INTERVAL, id)
            req = round(a.p[1]) if math.isfinite(a.p[1]) else 0
            link.send(M.MAVLink_message_interval_message(req & 0xFFFF, self._interval_us(link, req)))
            return ACCEPTED
        return self._send_once(link, tm.ID_TO_NAME.get(mid))

    def _cmd_request_autopilot_capabilities(self, link: UdpLink, a: CommandArgs) -> int:
        return self._send_once(link, "AUTOPILOT_VERSION")

    def _cmd_request_protocol_version(self, link: UdpLink, a: CommandArgs) -> int:
        # PX4 Mavlink::send_protocol_version: sent as MAVLink 2 even while the link is on 1.
        link.send(tm.protocol_version(self.ap, link.mavlink2), force_mavlink2=True)
        return ACCEPTED

    def _cmd_get_home_position(self, link: UdpLink, a: CommandArgs) -> int:
        return self._send_once(link, "HOME_POSITION")

    def _cmd_inject_failure(self, link: UdpLink, a: CommandArgs) -> int:
        return self.ap.failure.inject(a.t, a.p, self.ap.counters)

    def _send_once(self, link: UdpLink, name: str | None) -> int:
        """REQUEST_MESSAGE: PX4 sends the message, then ACKs (handle_request_message_command);
        an id it has no stream for is DENIED."""
        if name is None:
            return DENIED
        link.send(tm.BUILDERS[name](self.ap))
        return ACCEPTED

    def _interval_us(self, link: UdpLink, mid: int) -> int:
        """PX4 get_message_interval: the stream's interval, 0 when it is not streamed."""
        name = tm.ID_TO_NAME.get(mid)
        iv = self.ap.schedules[link.name].interval_ns.get(name) if name is not None else None
        return 0 if iv is None else iv // 1000

    def _arm_disarm(self, t: int, p: list[float], h: Health) -> int:
        cm = self.ap.commander
        if not all(math.isfinite(v) for v in p[0:2]) or round(p[0]) not in (0, 1):
            self.ap.counters["invalid_fields"] += 1
        was = cm.armed
        res = cm.handle_arm_disarm(t, p, h, self.ap.landed)
        if res == ACCEPTED and cm.armed and not was:
            self.ap.set_home()  # PX4 sets home on arming
        return res

    def _set_mode(self, t: int, p: list[float], h: Health) -> int:
        if not all(math.isfinite(v) for v in p[0:3]):
            self.ap.counters["invalid_fields"] += 1
        return self.ap.commander.handle_set_mode(t, p, h)

    def _termination(self, t: int, p1: float) -> int:
        if not math.isfinite(p1):
            self.ap.counters["invalid_fields"] += 1
        return self.ap.commander.handle_flight_termination(t, p1)

    def _reposition(self, t: int, p: list[float], lat: float, lon: float, alt: float, h: Health) -> int:
        """DO_REPOSITION (MAVSDK goto_location, QGC "Go to"): PX4's Commander switches to
        AUTO.LOITER when param2 has MAV_DO_REPOSITION_FLAGS_CHANGE_MODE; the navigator flies
        to param5/6/7 (current position / altitude where NaN), yaw param4, only while armed."""
        flags = int(p[1]) if math.isfinite(p[1]) else 0
        cm = self.ap.commander
        res = ACCEPTED
        if flags & M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE:
            res = cm.request_mode(t, "AUTO.LOITER", h)
        if res != ACCEPTED or not cm.armed:
            return res
        if not self.ap.navigator.reposition(self.ap.estimate, lat, lon, alt, p[3]):
            self.ap.counters["invalid_fields"] += 1
            return DENIED
        return ACCEPTED

    def _set_home(self, p: list[float], lat: float, lon: float, alt: float) -> int:
        """DO_SET_HOME (PX4 Commander): param1 1 = here; else param5/6/7 lat/lon/alt AMSL
        (DENIED when not finite)."""
        if math.isfinite(p[0]) and p[0] > 0.5:
            self.ap.set_home()
            return ACCEPTED
        if not (math.isfinite(lat) and math.isfinite(lon) and math.isfinite(alt) and abs(lat) <= 90 and abs(lon) <= 180):
            return DENIED
        cfg = self.ap.cfg
        n, e = tm.geodetic_to_ne(lat, lon, cfg.home_lat_deg, cfg.home_lon_deg)
        d = cfg.home_alt_m - alt
        if not all(abs(v) < 1e6 for v in (n, e, d)):
            return DENIED
        self.ap.set_home((n, e, d))
        return ACCEPTED


CommandHandler = Callable[[MavlinkReceiver, UdpLink, CommandArgs], int]

#: MAV_CMD id -> its handler; every other command is UNSUPPORTED.
_COMMAND_HANDLERS: dict[int, CommandHandler] = {
    M.MAV_CMD_COMPONENT_ARM_DISARM: MavlinkReceiver._cmd_arm_disarm,
    M.MAV_CMD_NAV_TAKEOFF: MavlinkReceiver._cmd_takeoff,
    M.MAV_CMD_NAV_LAND: MavlinkReceiver._cmd_land,
    M.MAV_CMD_NAV_RETURN_TO_LAUNCH: MavlinkReceiver._cmd_return_to_launch,
    M.MAV_CMD_DO_SET_MODE: MavlinkReceiver._cmd_set_mode,
    M.MAV_CMD_DO_REPOSITION: MavlinkReceiver._cmd_reposition,
    M.MAV_CMD_DO_SET_HOME: MavlinkReceiver._cmd_set_home,
    M.MAV_CMD_DO_FLIGHTTERMINATION: MavlinkReceiver._cmd_flight_termination,
    M.MAV_CMD_SET_MESSAGE_INTERVAL: MavlinkReceiver._cmd_set_message_interval,
    M.MAV_CMD_GET_MESSAGE_INTERVAL: MavlinkReceiver._cmd_get_message_interval,
    M.MAV_CMD_REQUEST_MESSAGE: MavlinkReceiver._cmd_request_message,
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: MavlinkReceiver._cmd_request_autopilot_capabilities,
    M.MAV_CMD_REQUEST_PROTOCOL_VERSION: MavlinkReceiver._cmd_request_protocol_version,
    M.MAV_CMD_GET_HOME_POSITION: MavlinkReceiver._cmd_get_home_position,
    M.MAV_CMD_INJECT_FAILURE: MavlinkReceiver._cmd_inject_failure,
}
