"""A pymavlink client flies the emulator like a PX4 SITL: arm, take off to 2 m, an offboard
velocity square, land, disarm.  Every wait is in sim time; the test thread drives the
autopilot (step + service_links) in lockstep with the client."""

from __future__ import annotations

import math
import socket
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from hil.autopilot import Autopilot, AutopilotConfig, LinkConfig
from hil.autopilot.modes import encode_custom_mode
from hil.autopilot.tlog import read_tlog
from vehicle import frames
from vehicle.sim import SimConfig, Simulation
from vehicle.worlds import generate_world

pytestmark = pytest.mark.integration

VEL_ONLY = 0b0000_1101_1100_0111  # velocity only (position, acceleration, yaw, yaw rate ignored)


class Client:
    """pymavlink client in lockstep with the autopilot (all waits in sim time)."""

    def __init__(self, ap: Autopilot, port: int) -> None:
        self.ap = ap
        self.conn: Any = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
        self.conn.target_system = 1
        self.conn.target_component = 1
        self.last: dict[str, Any] = {}
        self.acks: list[tuple[int, int]] = []
        self.texts: list[str] = []
        self.stream: Callable[[], None] | None = None
        self._next_stream_ns = 0
        self.stray: Callable[[], None] | None = None  # another program on another port
        self._next_stray_ns = 0

    def pump(self) -> None:
        ap = self.ap
        ap.step()
        if self.stream is not None and ap.time_ns >= self._next_stream_ns:
            self.stream()
            self._next_stream_ns = ap.time_ns + 50_000_000  # 20 Hz in sim time
        if self.stray is not None and ap.time_ns >= self._next_stray_ns:
            self.stray()
            self._next_stray_ns = ap.time_ns + 250_000_000
        ap.service_links()
        while True:
            m = self.conn.recv_match(blocking=False)
            if m is None:
                break
            t = m.get_type()
            self.last[t] = m
            if t == "COMMAND_ACK":
                self.acks.append((int(m.command), int(m.result)))
            elif t == "STATUSTEXT":
                self.texts.append(str(m.text))

    def wait(self, pred: Callable[[], bool], timeout_s: float, what: str) -> None:
        end = self.ap.time_ns + int(timeout_s * 1e9)
        while self.ap.time_ns < end:
            self.pump()
            if pred():
                return
        raise AssertionError(f"timed out after {timeout_s} s sim time waiting for {what}; texts={self.texts[-5:]}")

    def command(self, cmd: int, *params: float, timeout_s: float = 1.0) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        self.acks.clear()
        self.conn.mav.command_long_send(1, 1, cmd, 0, *p)
        self.wait(lambda: any(c == cmd for c, _ in self.acks), timeout_s, f"COMMAND_ACK {cmd}")
        return next(r for c, r in self.acks if c == cmd)

    def mode(self) -> int | None:
        hb = self.last.get("HEARTBEAT")
        return None if hb is None else int(hb.custom_mode)

    def armed(self) -> bool:
        hb = self.last.get("HEARTBEAT")
        return hb is not None and bool(hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    def pos(self) -> np.ndarray:
        m = self.last["LOCAL_POSITION_NED"]
        return np.array([m.x, m.y, m.z])


@pytest.fixture
def flight(tmp_path: Path) -> Any:
    sim = Simulation(SimConfig(), generate_world("open"), seed=3)
    probe = mavutil.mavlink_connection("udpin:127.0.0.1:0")
    port = probe.port.getsockname()[1]
    probe.close()
    cfg = AutopilotConfig(
        links=[LinkConfig(name="offboard", local_port=0, remote_port=port)],
        tlog_path=tmp_path / "flight.tlog",
    )
    ap = Autopilot(sim, cfg, seed=3)
    client = Client(ap, port)
    yield ap, client, sim, tmp_path
    client.conn.close()
    ap.close()
    sim.close()


def test_arm_takeoff_offboard_square_land_disarm(flight: Any) -> None:
    ap, c, sim, tmp_path = flight
    c.wait(lambda: "HEARTBEAT" in c.last, 2.0, "first HEARTBEAT")
    hb = c.last["HEARTBEAT"]
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_PX4 and hb.type == mavlink.MAV_TYPE_QUADROTOR
    assert c.mode() == encode_custom_mode("AUTO.LOITER")

    # Parameter protocol: MIS_TAKEOFF_ALT = 2 m, answered by PARAM_VALUE.
    c.conn.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", 2.0, mavlink.MAV_PARAM_TYPE_REAL32)
    c.wait(lambda: "PARAM_VALUE" in c.last and c.last["PARAM_VALUE"].param_value == 2.0, 1.0, "PARAM_VALUE")

    # From now on another program on another port sends garbage and valid packets:
    # PX4 keeps its partner (mavlink_receiver.cpp set_client_source_initialized).
    stray_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stray_sock.bind(("127.0.0.1", 0))
    stray_mav = mavlink.MAVLink(None, srcSystem=254, srcComponent=1)
    dest = ("127.0.0.1", ap.links["offboard"].local_port)
    hb = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)

    def stray() -> None:
        stray_sock.sendto(b"\x00not mavlink at all" * 8, dest)
        stray_sock.sendto(bytes(hb.pack(stray_mav)), dest)

    c.stray = stray
    partner = ap.links["offboard"].remote

    # Wait (sim time) until the pre-arm checks pass, as PX4's mavsdk_tests do, then arm.
    prearm = mavlink.MAV_SYS_STATUS_PREARM_CHECK
    c.wait(lambda: "SYS_STATUS" in c.last and c.last["SYS_STATUS"].onboard_control_sensors_health & prearm,
           10.0, "pre-arm checks")
    assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
    c.wait(c.armed, 1.5, "armed HEARTBEAT")

    # Take off with PX4's default altitude semantics (param7 NaN -> MIS_TAKEOFF_ALT).
    nan = math.nan
    assert c.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, nan) == mavlink.MAV_RESULT_ACCEPTED
    c.wait(lambda: c.mode() == encode_custom_mode("AUTO.LOITER") and c.pos()[2] < -1.8, 15.0, "take-off to 2 m")
    c.wait(lambda: abs(c.last["LOCAL_POSITION_NED"].vz) < 0.1, 5.0, "settled after take-off")
    assert -2.3 < c.pos()[2] < -1.7
    assert abs(sim.true_state().position_enu_m[2] - 2.0) < 0.3

    # Offboard: refused before any setpoint, then MAVSDK's pattern (stream, then switch).
    main_offboard = 6
    assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, main_offboard, 0) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    vel = [0.0, 0.0, 0.0]

    def send_sp() -> None:
        c.conn.mav.set_position_target_local_ned_send(
            ap.time_boot_ms, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, VEL_ONLY,
            0, 0, 0, vel[0], vel[1], vel[2], 0, 0, 0, 0.0, 0,
        )

    c.stream = send_sp
    c.pump()
    assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, main_offboard, 0) == mavlink.MAV_RESULT_ACCEPTED
    c.wait(lambda: c.mode() == encode_custom_mode("OFFBOARD"), 1.5, "OFFBOARD heartbeat")

    start = c.pos().copy()
    corners = [start.copy()]
    speeds: list[float] = []
    for vn, ve in ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0)):
        vel[:] = [vn, ve, 0.0]
        end = ap.time_ns + 3_000_000_000
        c.wait(lambda end=end: ap.time_ns >= end, 3.5, "leg")
        lp = c.last["LOCAL_POSITION_NED"]
        speeds.append(float(np.dot([lp.vx, lp.vy], [vn, ve])))
        vel[:] = [0.0, 0.0, 0.0]
        c.wait(lambda: np.linalg.norm([c.last["LOCAL_POSITION_NED"].vx, c.last["LOCAL_POSITION_NED"].vy]) < 0.1,
               4.0, "stop after leg")
        corners.append(c.pos().copy())
    print("legs", corners, speeds)
    legs = [corners[i + 1] - corners[i] for i in range(4)]
    for leg, (dn, de) in zip(legs, ((1, 0), (0, 1), (-1, 0), (0, -1)), strict=True):
        assert float(np.dot(leg[0:2], [dn, de])) > 2.2, f"leg {leg} did not move ~3 m along {(dn, de)}"
        assert abs(float(leg[2])) < 0.3
    assert all(0.85 < v < 1.3 for v in speeds), speeds
    assert float(np.linalg.norm(corners[-1][0:2] - corners[0][0:2])) < 0.8
    # The estimate the client saw agrees with the truth (NED origin = start position).
    truth_ned = frames.enu_to_ned(np.asarray(sim.true_state().position_enu_m) - ap.origin_enu)
    assert float(np.linalg.norm(truth_ned - ap.estimate.position_ned)) < 0.5

    # Land, then disarm (PX4 would also auto-disarm after COM_DISARM_LAND).
    assert c.command(mavlink.MAV_CMD_NAV_LAND) == mavlink.MAV_RESULT_ACCEPTED
    c.stream = None
    c.wait(lambda: "EXTENDED_SYS_STATE" in c.last
           and c.last["EXTENDED_SYS_STATE"].landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND, 15.0, "landed")
    assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0) == mavlink.MAV_RESULT_ACCEPTED
    c.wait(lambda: not c.armed(), 1.5, "disarmed HEARTBEAT")
    assert sim.true_state().position_enu_m[2] < 0.2
    assert not sim.collisions() or all("ground" in str(x.other).lower() for x in sim.collisions())
    assert ap.counters["bad_crc"] == 0 and ap.counters["rejected_unsigned"] == 0
    assert ap.links["offboard"].remote == partner and ap.counters["bad_data"] > 100
    stray_sock.close()

    ap.close()
    records = list(read_tlog(tmp_path / "flight.tlog"))
    assert len(records) > 1000
    ts = [r[0] for r in records]
    assert ts == sorted(ts) and ts[-1] <= ap.time_ns // 1000
