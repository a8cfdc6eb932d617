"""Offboard MAVLink client (pymavlink), PX4 conventions.

Identifies as component 196 (MAV_COMP_ID_OBSTACLE_AVOIDANCE), MAV_TYPE_ONBOARD_CONTROLLER.
Velocity + yaw setpoints in MAV_FRAME_LOCAL_NED whose ``time_boot_ms`` is the capture time
(ms) of the frame they answer. Mode changes with MAV_CMD_DO_SET_MODE and PX4's custom mode
(main mode in bits 16-23; 6 = OFFBOARD). All waits for COMMAND_ACK use a wall timeout.
"""

from __future__ import annotations

import math
import os
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from avoidance.config import MavlinkConfig  # noqa: E402
from avoidance.errors import MavlinkError  # noqa: E402

PX4_MAIN_MODE_OFFBOARD = 6
PX4_MAIN_MODE_AUTO = 4
# ignore position, acceleration and yaw rate: use velocity + yaw
TYPE_MASK_VELOCITY_YAW = (
    mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
)
TELEMETRY_NAMES = ("p_coll", "v_d", "psi_t", "delta_h", "delta_v", "scale_s", "offset_t", "lat_ms")


@dataclass(frozen=True)
class Pose:
    time_boot_ms: int
    position_ned_m: tuple[float, float, float]
    velocity_ned_mps: tuple[float, float, float]


@dataclass
class AutopilotState:
    system: int | None = None
    component: int | None = None
    last_heartbeat_wall: float | None = None
    armed: bool = False
    custom_mode: int = 0
    poses: deque[Pose] = field(default_factory=lambda: deque(maxlen=64))
    yaws: deque[tuple[int, float]] = field(default_factory=lambda: deque(maxlen=64))
    tilts: deque[tuple[int, float, float]] = field(default_factory=lambda: deque(maxlen=64))  # ms, roll, pitch (rad)
    estimator_flags: int | None = None
    home_alt_m: float | None = None
    global_alt_m: float | None = None
    relative_alt_m: float | None = None
    landed_state: int | None = None
    newest_ms: int = 0
    status_texts: list[str] = field(default_factory=list)

    @property
    def main_mode(self) -> int:
        return (self.custom_mode >> 16) & 0xFF


class OffboardClient:
    """The stack's one MAVLink connection to the autopilot.

    Owns the pymavlink connection, what the autopilot last said (``ap``: heartbeat, pose,
    attitude, home, landed state, status texts) and the COMMAND_ACKs waiting to be read;
    sends heartbeats, commands (arm, take-off, mode, land), velocity + yaw setpoints and the
    stack's NAMED_VALUE_FLOAT telemetry.
    It does not decide anything: which setpoint to send, and when, is the caller's
    (``avoidance.app``); it never reads cameras or touches the perception pipeline.
    """

    def __init__(self, url: str, cfg: MavlinkConfig) -> None:
        self.cfg = cfg
        self.url = url
        try:
            self.conn: Any = mavutil.mavlink_connection(
                url, source_system=cfg.source_system, source_component=cfg.source_component, dialect="common"
            )
        except Exception as exc:  # pymavlink raises OSError/ValueError/... depending on the URL
            raise MavlinkError(f"--mavlink {url}: cannot open: {exc}") from exc
        self.ap = AutopilotState()
        self._acks: deque[Any] = deque(maxlen=64)
        self._last_hb_ns: int | None = None

    # ---------------------------------------------------------------- receiving
    def _handle(self, m: Any) -> None:
        t = m.get_type()
        if t == "BAD_DATA":
            return
        if t == "HEARTBEAT":
            self._on_heartbeat(m)
            return
        if self.ap.system is not None and m.get_srcSystem() != self.ap.system:
            return
        handler = _HANDLERS.get(t)
        if handler is not None:
            handler(self, m)

    def _on_heartbeat(self, m: Any) -> None:
        """The first autopilot heard is the one flown with; GCSs and onboard computers are not."""
        if m.autopilot == mavlink.MAV_AUTOPILOT_INVALID or m.type in (
            mavlink.MAV_TYPE_GCS,
            mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
        ):
            return
        src_sys = m.get_srcSystem()
        if self.ap.system is None:
            self.ap.system, self.ap.component = src_sys, m.get_srcComponent()
        if src_sys != self.ap.system:
            return
        self.ap.last_heartbeat_wall = time.monotonic()
        self.ap.armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        self.ap.custom_mode = int(m.custom_mode)

    def _on_local_position(self, m: Any) -> None:
        self.ap.poses.append(Pose(int(m.time_boot_ms), (m.x, m.y, m.z), (m.vx, m.vy, m.vz)))
        self.ap.newest_ms = max(self.ap.newest_ms, int(m.time_boot_ms))

    def _on_attitude(self, m: Any) -> None:
        self.ap.yaws.append((int(m.time_boot_ms), float(m.yaw)))
        self.ap.tilts.append((int(m.time_boot_ms), float(m.roll), float(m.pitch)))
        self.ap.newest_ms = max(self.ap.newest_ms, int(m.time_boot_ms))

    def _on_estimator_status(self, m: Any) -> None:
        self.ap.estimator_flags = int(m.flags)

    def _on_home_position(self, m: Any) -> None:
        self.ap.home_alt_m = m.altitude / 1000.0

    def _on_global_position(self, m: Any) -> None:
        self.ap.global_alt_m = m.alt / 1000.0
        self.ap.relative_alt_m = m.relative_alt / 1000.0

    def _on_extended_sys_state(self, m: Any) -> None:
        self.ap.landed_state = int(m.landed_state)

    def _on_command_ack(self, m: Any) -> None:
        self._acks.append(m)

    def _on_statustext(self, m: Any) -> None:
        self.ap.status_texts.append(str(m.text))

    def poll(self, timeout_s: float = 0.0) -> int:
        """Handle every message waiting (and wait up to ``timeout_s`` wall for the first)."""
        n = 0
        deadline = time.monotonic() + timeout_s
        while True:
            m = self.conn.recv_match(blocking=False)
            if m is None:
                if n or time.monotonic() >= deadline:
                    return n
                time.sleep(0.001)
                continue
            self._handle(m)
            n += 1

    def pose_at(self, capture_ms: int) -> tuple[Pose | None, float | None]:
        """Newest LOCAL_POSITION_NED and yaw with time_boot_ms <= capture_ms; drains up to
        ``telemetry_drain_ms`` (wall) while the newest telemetry is older than the frame."""
        deadline = time.monotonic() + self.cfg.telemetry_drain_ms / 1000.0
        self.poll()
        while self.ap.newest_ms < capture_ms and time.monotonic() < deadline:
            self.poll(timeout_s=0.005)
        pose = next((p for p in reversed(self.ap.poses) if p.time_boot_ms <= capture_ms), None)
        yaw = next((y for (ms, y) in reversed(self.ap.yaws) if ms <= capture_ms), None)
        return pose, yaw

    def tilt_at(self, capture_ms: int) -> tuple[float, float] | None:
        """Roll and pitch (rad, PX4's FRD convention) at or before ``capture_ms``."""
        return next(((r, p) for (ms, r, p) in reversed(self.ap.tilts) if ms <= capture_ms), None)

    def estimate_healthy(self) -> bool:
        """A position estimate is flowing and, if the autopilot reports it, the EKF is happy."""
        if not self.ap.poses or not self.ap.yaws:
            return False
        flags = self.ap.estimator_flags
        if flags is None:
            return True
        need = mavlink.ESTIMATOR_ATTITUDE | mavlink.ESTIMATOR_VELOCITY_HORIZ | mavlink.ESTIMATOR_POS_HORIZ_REL
        bad = mavlink.ESTIMATOR_GPS_GLITCH | mavlink.ESTIMATOR_ACCEL_ERROR
        return (flags & need) == need and not (flags & bad)

    # ---------------------------------------------------------------- sending
    def heartbeat(self, critical: bool = False) -> None:
        state = mavlink.MAV_STATE_CRITICAL if critical else mavlink.MAV_STATE_ACTIVE
        self.conn.mav.heartbeat_send(
            mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, state
        )

    def heartbeat_due(self, now_ns: int, critical: bool) -> None:
        """1 Hz in capture time (or at once on a state change to critical)."""
        period = int(self.cfg.heartbeat_period_s * 1e9)
        if self._last_hb_ns is None or now_ns - self._last_hb_ns >= period or now_ns < self._last_hb_ns:
            self.heartbeat(critical)
            self._last_hb_ns = now_ns

    def _target(self) -> tuple[int, int]:
        return (self.ap.system or 1, self.ap.component or 1)

    def command(self, cmd: int, params: tuple[float, ...]) -> int:
        """COMMAND_LONG and its COMMAND_ACK result (waits ``command_ack_timeout_s`` wall)."""
        p = list(params) + [0.0] * (7 - len(params))
        ts, tc = self._target()
        self.conn.mav.command_long_send(ts, tc, cmd, 0, *p)
        deadline = time.monotonic() + self.cfg.command_ack_timeout_s
        while time.monotonic() < deadline:
            self.poll(timeout_s=0.01)
            while self._acks:
                a = self._acks.popleft()
                if a.command != cmd:
                    continue
                if a.result == mavlink.MAV_RESULT_IN_PROGRESS:
                    continue
                return int(a.result)
        raise MavlinkError(f"no COMMAND_ACK for command {cmd} within {self.cfg.command_ack_timeout_s} s")

    def arm(self) -> int:
        return self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,))

    def takeoff(self, altitude_m: float) -> int:
        """MAV_CMD_NAV_TAKEOFF; PX4 wants param7 in AMSL, so home altitude is added if known."""
        home = self.ap.home_alt_m
        if home is None and self.ap.global_alt_m is not None and self.ap.relative_alt_m is not None:
            home = self.ap.global_alt_m - self.ap.relative_alt_m
        alt = float("nan") if home is None else home + altitude_m
        nan = float("nan")
        return self.command(mavlink.MAV_CMD_NAV_TAKEOFF, (-1.0, 0.0, 0.0, nan, nan, nan, alt))

    def set_offboard(self) -> int:
        return self.command(
            mavlink.MAV_CMD_DO_SET_MODE,
            (float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(PX4_MAIN_MODE_OFFBOARD), 0.0),
        )

    def land(self) -> int:
        nan = float("nan")
        return self.command(mavlink.MAV_CMD_NAV_LAND, (0.0, 0.0, 0.0, nan, nan, nan, nan))

    def setpoint(self, time_boot_ms: int, vn: float, ve: float, vd: float, yaw_rad: float) -> None:
        ts, tc = self._target()
        self.conn.mav.set_position_target_local_ned_send(
            time_boot_ms & 0xFFFFFFFF,
            ts,
            tc,
            mavlink.MAV_FRAME_LOCAL_NED,
            TYPE_MASK_VELOCITY_YAW,
            0.0,
            0.0,
            0.0,
            vn,
            ve,
            vd,
            0.0,
            0.0,
            0.0,
            yaw_rad,
            0.0,
        )

    def telemetry(self, time_boot_ms: int, values: dict[str, float]) -> None:
        for name in TELEMETRY_NAMES:
            if name in values:
                v = float(values[name])
                self.conn.mav.named_value_float_send(
                    time_boot_ms & 0xFFFFFFFF, name.encode(), v if math.isfinite(v) else float("nan")
                )

    def close(self) -> None:
        self.conn.close()


#: message type -> what it updates (HEARTBEAT is handled first, every other type is ignored)
_HANDLERS: dict[str, Callable[[OffboardClient, Any], None]] = {
    "LOCAL_POSITION_NED": OffboardClient._on_local_position,
    "ATTITUDE": OffboardClient._on_attitude,
    "ESTIMATOR_STATUS": OffboardClient._on_estimator_status,
    "HOME_POSITION": OffboardClient._on_home_position,
    "GLOBAL_POSITION_INT": OffboardClient._on_global_position,
    "EXTENDED_SYS_STATE": OffboardClient._on_extended_sys_state,
    "COMMAND_ACK": OffboardClient._on_command_ack,
    "STATUSTEXT": OffboardClient._on_statustext,
}
