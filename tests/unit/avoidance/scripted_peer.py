"""A scripted PX4-like autopilot + lockstep frame server, for the stack's own tests only.

Not the harness (hil/ is): just enough of PX4's MAVLink behaviour (heartbeat with PX4
custom_mode, LOCAL_POSITION_NED/ATTITUDE, COMMAND_ACK for arm/take-off/mode/land, offboard
velocity setpoints integrated kinematically) and of the frame transport to fly a mission.
"""

from __future__ import annotations

import math
import os
import select
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from avoidance.camera import wire  # noqa: E402


@dataclass
class PeerLog:
    setpoint_ms: list[int] = field(default_factory=list)
    acks: list[tuple[int, int, int]] = field(default_factory=list)  # seq, capture ns, encoding
    commands: list[int] = field(default_factory=list)
    ack_without_setpoint: list[int] = field(default_factory=list)
    offboard_before_setpoint: bool = False
    heartbeats_from: set[tuple[int, int]] = field(default_factory=set)
    critical_heartbeats: int = 0
    named: dict[str, list[float]] = field(default_factory=dict)
    final_position: tuple[float, float, float] = (0.0, 0.0, 0.0)


def free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = int(s.getsockname()[1])
    s.close()
    return port


class ScriptedPeer:
    def __init__(
        self,
        mav_port: int,
        frames: Callable[[int, tuple[float, float, float], float], list[bytes]],
        refuse: set[int] | None = None,
        dt_ns: int = 100_000_000,
    ) -> None:
        self.mav = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{mav_port}", source_system=1, source_component=1, dialect="common"
        )
        self.srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.srv.bind(("127.0.0.1", 0))
        self.srv.listen(1)
        self.frame_port = int(self.srv.getsockname()[1])
        self.frames = frames
        self.refuse = refuse or set()
        self.dt_ns = dt_ns
        self.log = PeerLog()
        self.t_ns = 0
        self.pos = np.zeros(3)  # NED
        self.yaw = 0.0
        self.armed = False
        self.main_mode = 3  # POSCTL
        self.sub_mode = 0
        self.vel_sp = np.zeros(3)
        self.yaw_sp = 0.0
        self.climb_to: float | None = None
        self.landing = False

    # -------------------------------------------------------------- mavlink
    def _send_state(self) -> None:
        ms = self.t_ns // 1_000_000
        custom = (self.main_mode << 16) | (self.sub_mode << 24)
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        self.mav.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, base, custom, 4)
        self.mav.mav.local_position_ned_send(ms, *self.pos, *self.vel_sp)
        self.mav.mav.attitude_send(ms, 0.0, 0.0, self.yaw, 0.0, 0.0, 0.0)
        on_ground = self.pos[2] > -0.05
        self.mav.mav.extended_sys_state_send(
            0, mavlink.MAV_LANDED_STATE_ON_GROUND if on_ground else mavlink.MAV_LANDED_STATE_IN_AIR
        )

    def _drain(self) -> None:
        while True:
            m = self.mav.recv_match(blocking=False)
            if m is None:
                return
            t = m.get_type()
            if t == "HEARTBEAT":
                self.log.heartbeats_from.add((m.get_srcSystem(), m.get_srcComponent()))
                if m.system_status == mavlink.MAV_STATE_CRITICAL:
                    self.log.critical_heartbeats += 1
            elif t == "SET_POSITION_TARGET_LOCAL_NED":
                self.log.setpoint_ms.append(int(m.time_boot_ms))
                if self.main_mode == 6:
                    self.vel_sp = np.array([m.vx, m.vy, m.vz])
                    self.yaw_sp = m.yaw
            elif t == "NAMED_VALUE_FLOAT":
                self.log.named.setdefault(m.name, []).append(m.value)
            elif t == "COMMAND_LONG":
                self._command(m)

    def _command(self, m: object) -> None:
        cmd = int(m.command)  # type: ignore[attr-defined]
        self.log.commands.append(cmd)
        ok = cmd not in self.refuse
        if ok and cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            self.armed = True
        elif ok and cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
            self.main_mode, self.sub_mode, self.climb_to = 4, 2, 2.5
        elif ok and cmd == mavlink.MAV_CMD_DO_SET_MODE:
            if not self.log.setpoint_ms:
                self.log.offboard_before_setpoint = True
                ok = False
            else:
                self.main_mode = int(m.param2)  # type: ignore[attr-defined]
        elif ok and cmd == mavlink.MAV_CMD_NAV_LAND:
            self.main_mode, self.sub_mode, self.landing = 4, 6, True
        res = mavlink.MAV_RESULT_ACCEPTED if ok else mavlink.MAV_RESULT_DENIED
        self.mav.mav.command_ack_send(cmd, res)

    def _physics(self) -> None:
        dt = self.dt_ns * 1e-9
        if self.landing:
            self.pos[2] = min(0.0, self.pos[2] + 1.5 * dt)
            if self.pos[2] >= 0.0:
                self.armed = False
        elif self.climb_to is not None and self.main_mode == 4:
            self.pos[2] = max(-self.climb_to, self.pos[2] - 1.5 * dt)
        elif self.main_mode == 6:
            self.pos += self.vel_sp * dt
            self.yaw = self.yaw_sp

    # -------------------------------------------------------------- lockstep
    def serve(self, max_steps: int, wall_timeout_s: float = 60.0) -> None:
        self.srv.settimeout(wall_timeout_s)
        conn, _ = self.srv.accept()
        conn.settimeout(None)
        buf = b""
        deadline = time.monotonic() + wall_timeout_s
        try:
            for k in range(max_steps):
                self.t_ns = k * self.dt_ns
                self._drain()
                self._send_state()
                msgs = self.frames(k, tuple(self.pos), self.yaw)  # type: ignore[arg-type]
                if not msgs:
                    time.sleep(0.005)
                    self._physics()
                    continue
                for b in msgs:
                    conn.sendall(b)
                while len(buf) < wire.HEADER_SIZE:
                    self._drain()
                    r, _, _ = select.select([conn], [], [], 0.01)
                    if r:
                        chunk = conn.recv(4096)
                        if not chunk:
                            return
                        buf += chunk
                    if time.monotonic() > deadline:
                        raise TimeoutError("stack did not ack in time")
                hd = wire.unpack_header(buf[: wire.HEADER_SIZE])
                buf = buf[wire.HEADER_SIZE :]
                time.sleep(0.002)
                self._drain()
                self.log.acks.append((hd.seq, hd.capture_time_ns, hd.encoding))
                if hd.encoding == wire.ACK_ANSWERED and hd.capture_time_ns // 1_000_000 not in self.log.setpoint_ms:
                    self.log.ack_without_setpoint.append(hd.seq)
                self._physics()
            conn.sendall(wire.encode_end())
        except (BrokenPipeError, ConnectionResetError):
            return
        finally:
            self.log.final_position = (float(self.pos[0]), float(self.pos[1]), float(self.pos[2]))
            conn.close()
            self.srv.close()
            self.mav.close()


def yaw_dist(a: float, b: float) -> float:
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)
