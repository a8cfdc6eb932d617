"""PX4 conformance of the MAVLink link layer: partner, signing, targeting, protocol version,
message intervals and streams.  Each test names the PX4 source it follows and
talks to the emulator over UDP as a client would (pymavlink), in lockstep (sim-time waits)."""

from __future__ import annotations

import argparse
import socket
from collections.abc import Iterator
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as M

from hil.autopilot import Autopilot, AutopilotConfig, LinkConfig, serve
from hil.autopilot.autopilot import signing_timestamp_now
from hil.autopilot.testing import LockstepClient
from vehicle.sim import SimConfig, Simulation
from vehicle.worlds import generate_world

Factory = Any  # the make_ap fixture (conftest.py)
HZ = 250  # physics ticks per sim second
KEY = bytes(range(32))


class Peer:
    """A bare pymavlink UDP endpoint (its own socket and port), optionally signing."""

    def __init__(self, key: bytes | None = None, sysid: int = 255, compid: int = 190) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.sock.bind(("127.0.0.1", 0))
        self.addr = ("127.0.0.1", int(self.sock.getsockname()[1]))
        self.mav = M.MAVLink(self, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 3
            self.mav.signing.timestamp = signing_timestamp_now()
        self.dest: tuple[str, int] = ("127.0.0.1", 9)
        self.received: list[Any] = []
        self.raw: list[bytes] = []

    def write(self, buf: bytes) -> None:
        self.sock.sendto(bytes(buf), self.dest)

    def send_raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.dest)

    def poll(self) -> None:
        while True:
            try:
                data = self.sock.recv(65535)
            except (BlockingIOError, InterruptedError):
                return
            self.raw.append(data)
            for m in self.mav.parse_buffer(data) or []:
                if m.get_type() != "BAD_DATA":
                    self.received.append(m)

    def count(self, name: str) -> int:
        return sum(1 for m in self.received if m.get_type() == name)

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def rig() -> Iterator[Any]:
    """factory(key=None, remote_port=None) -> (Autopilot, client Peer whose port is the link's
    configured remote, like PX4 SITL's 14540), plus make_peer() for strangers."""
    made: list[Any] = []

    def factory(key: bytes | None = None, client_key: bytes | None = None) -> tuple[Autopilot, Peer]:
        client = Peer(client_key)
        sim = Simulation(SimConfig(), generate_world("open"), seed=0)
        link = LinkConfig(name="offboard", local_port=0, remote_port=client.addr[1])
        ap = Autopilot(sim, AutopilotConfig(links=[link], signing_key_hex=key.hex() if key else None), seed=0)
        client.dest = ("127.0.0.1", ap.links["offboard"].local_port)
        made.extend([client, ap, sim])
        return ap, client

    def make_peer(ap: Autopilot, key: bytes | None = None) -> Peer:
        p = Peer(key, sysid=77, compid=1)
        p.dest = ("127.0.0.1", ap.links["offboard"].local_port)
        made.append(p)
        return p

    factory.peer = make_peer  # type: ignore[attr-defined]
    yield factory
    for obj in made:
        obj.close()


def run(ap: Autopilot, peers: list[Peer], ticks: int) -> None:
    for _ in range(ticks):
        ap.step()
        ap.service_links()
        for p in peers:
            p.poll()


def test_partner_is_fixed_once_and_a_stray_port_does_not_take_the_stream(rig: Any) -> None:
    """PX4 src/modules/mavlink/mavlink_receiver.cpp, MavlinkReceiver::run: the UDP partner
    ("partner IP") is set once (set_client_source_initialized) and never follows a later
    sender; until then the link sends to its configured remote port (px4-rc.mavlink -o)."""
    ap, client = rig()
    stray = rig.peer(ap)
    run(ap, [client, stray], HZ)
    assert client.count("HEARTBEAT") >= 1  # configured remote gets telemetry before any input
    stray.send_raw(b"\xfd\x09garbage that is no packet")  # garbage first: latches nothing
    run(ap, [client, stray], 5)
    assert not ap.links["offboard"].partner_latched
    client.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    run(ap, [client, stray], 5)
    assert ap.links["offboard"].partner_latched and ap.links["offboard"].remote == client.addr
    # A stray sender, valid packets and garbage: the stream stays with the partner.
    for _ in range(20):
        stray.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        stray.send_raw(bytes(range(256)))
    stray.mav.param_request_list_send(1, 1)
    client.received.clear()
    run(ap, [client, stray], HZ)
    assert ap.links["offboard"].remote == client.addr
    assert 29 <= client.count("LOCAL_POSITION_NED") <= 31
    assert stray.received == [] and stray.raw == []
    # PX4 still handles a stranger's messages (answers go to the partner): the parameter list.
    assert client.count("PARAM_VALUE") == len(ap.params) + 1  # + _HASH_CHECK


def test_signing_accepts_unsigned_only_what_px4_sign_control_allows(rig: Any) -> None:
    """PX4 src/modules/mavlink/mavlink_sign_control.cpp, MavlinkSignControl::accept_unsigned:
    with signing on only RADIO_STATUS, ADSB_VEHICLE and COLLISION pass unsigned; and an
    unsigned packet never fixes the partner of a signed link."""
    ap, client = rig(key=KEY, client_key=KEY)
    stray = rig.peer(ap)  # unsigned
    stray.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)  # first, unsigned
    run(ap, [client, stray], 5)
    assert not ap.links["offboard"].partner_latched
    client.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    run(ap, [client, stray], 5)
    assert ap.links["offboard"].remote == client.addr
    before = ap.counters["rejected_unsigned"]
    stray.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    stray.mav.param_request_list_send(1, 1)
    stray.mav.timesync_send(0, 42)
    client.received.clear()
    run(ap, [client, stray], HZ // 2)
    assert ap.counters["rejected_unsigned"] == before + 3
    assert client.count("PARAM_VALUE") == 0 and not any(
        m.get_type() == "TIMESYNC" and m.tc1 != 0 for m in client.received)
    assert ap.links["offboard"].remote == client.addr and client.count("LOCAL_POSITION_NED") >= 14
    assert all(m._signed for m in client.received)
    seen = ap.counters["messages_received"]
    stray.mav.radio_status_send(200, 190, 100, 90, 80, 0, 0)  # on PX4's unsigned list
    run(ap, [client, stray], 2)
    assert ap.counters["messages_received"] == seen + 1
    client.mav.param_request_list_send(1, 1)  # signed: answered
    run(ap, [client, stray], 2)
    assert client.count("PARAM_VALUE") == len(ap.params) + 1  # + _HASH_CHECK


def test_mavlink1_until_a_mavlink2_packet_arrives(rig: Any) -> None:
    """PX4 src/modules/mavlink/mavlink_main.cpp (MAV_PROTO_VER 0, the default): MAVLink 1
    until a MAVLink 2 packet is received, then MAVLink 2."""
    ap, client = rig()
    run(ap, [client], HZ)
    assert client.raw and all(d[0] == 0xFE for d in client.raw)
    assert client.count("ODOMETRY") == 0  # id 331 has no MAVLink 1 frame
    client.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    run(ap, [client], 2)
    client.raw.clear()
    client.received.clear()
    run(ap, [client], HZ // 5)
    assert client.raw and all(d[0] == 0xFD for d in client.raw)
    assert client.count("ODOMETRY") >= 5


def test_command_targeting_follows_evaluate_target_ok(make_ap: Factory) -> None:
    """PX4 src/modules/mavlink/mavlink_receiver.cpp, MavlinkReceiver::evaluate_target_ok and
    handle_message_command_both: target_system 0 is FAILED except for
    REQUEST_AUTOPILOT_CAPABILITIES / REQUEST_PROTOCOL_VERSION; another component is FAILED;
    setpoints are taken only for this component or MAV_COMP_ID_ALL."""
    ap, c = make_ap()
    c.step(HZ * 3)
    arm = M.MAV_CMD_COMPONENT_ARM_DISARM
    assert c.command(arm, 1, target=(0, 0)) == M.MAV_RESULT_FAILED and not ap.armed
    assert c.command(arm, 1, target=(1, 5)) == M.MAV_RESULT_FAILED and not ap.armed
    assert c.command(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1, target=(0, 0)) == M.MAV_RESULT_ACCEPTED
    assert c.command(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1, target=(1, 42)) == M.MAV_RESULT_ACCEPTED
    vel_only = 0b0000_1101_1100_0111
    c.send(M.MAVLink_set_position_target_local_ned_message(
        ap.time_boot_ms, 1, 5, M.MAV_FRAME_LOCAL_NED, vel_only, 0, 0, 0, 0.5, 0, 0, 0, 0, 0, 0, 0))
    c.service()
    assert ap.offboard_last_ns is None  # another component's setpoint
    c.send(M.MAVLink_set_position_target_local_ned_message(
        ap.time_boot_ms, 1, 0, M.MAV_FRAME_LOCAL_NED, vel_only, 0, 0, 0, 0.5, 0, 0, 0, 0, 0, 0, 0))
    c.service()
    assert ap.offboard_last_ns == ap.time_ns
    assert c.command(arm, 1, target=(1, 0)) == M.MAV_RESULT_ACCEPTED and ap.armed


def test_set_message_interval_refuses_heartbeat_and_unknown_ids(make_ap: Factory) -> None:
    """PX4 src/modules/mavlink/mavlink_receiver.cpp, MavlinkReceiver::set_message_interval:
    HEARTBEAT and ids without a stream return PX4_ERROR, acknowledged FAILED; the heartbeat
    keeps its 1 Hz.  get_message_interval answers MESSAGE_INTERVAL (0: not streamed)."""
    ap, c = make_ap()
    smi = M.MAV_CMD_SET_MESSAGE_INTERVAL
    assert c.command(smi, M.MAVLINK_MSG_ID_HEARTBEAT, -1) == M.MAV_RESULT_FAILED
    assert c.command(smi, M.MAVLINK_MSG_ID_HEARTBEAT, 100_000) == M.MAV_RESULT_FAILED
    assert c.command(smi, 60_000, 100_000) == M.MAV_RESULT_FAILED
    c.received.clear()
    c.step(HZ * 2)
    assert sum(1 for m in c.received if m.get_type() == "HEARTBEAT") == 2
    c.received.clear()
    assert c.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED) == M.MAV_RESULT_ACCEPTED
    types = [m.get_type() for m in c.received]
    assert types.index("MESSAGE_INTERVAL") < types.index("COMMAND_ACK")
    mi = c.last["MESSAGE_INTERVAL"]
    assert (mi.message_id, mi.interval_us) == (M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 33_333)
    assert c.command(smi, M.MAVLINK_MSG_ID_ODOMETRY, -1) == M.MAV_RESULT_ACCEPTED
    assert c.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ODOMETRY) == M.MAV_RESULT_ACCEPTED
    assert c.last["MESSAGE_INTERVAL"].interval_us == 0


def test_request_message_sends_before_the_ack_and_denies_unknown_ids(make_ap: Factory) -> None:
    """PX4 src/modules/mavlink/mavlink_receiver.cpp, handle_request_message_command: the
    stream's message is sent, then the ACK; an id without a stream is DENIED.  Also
    REQUEST_AUTOPILOT_CAPABILITIES and GET_HOME_POSITION."""
    ap, c = make_ap()
    c.step(HZ)
    for mid, name in ((M.MAVLINK_MSG_ID_HIGHRES_IMU, "HIGHRES_IMU"), (M.MAVLINK_MSG_ID_ODOMETRY, "ODOMETRY"),
                      (M.MAVLINK_MSG_ID_HOME_POSITION, "HOME_POSITION"), (M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                                                          "AUTOPILOT_VERSION")):
        c.received.clear()
        assert c.command(M.MAV_CMD_REQUEST_MESSAGE, mid) == M.MAV_RESULT_ACCEPTED, name
        types = [m.get_type() for m in c.received]
        assert name in types and types.index(name) < types.index("COMMAND_ACK"), (name, types)
    assert c.command(M.MAV_CMD_REQUEST_MESSAGE, 9_999) == M.MAV_RESULT_DENIED
    c.received.clear()
    assert c.command(M.MAV_CMD_GET_HOME_POSITION) == M.MAV_RESULT_ACCEPTED
    assert [m.get_type() for m in c.received][:2] == ["HOME_POSITION", "COMMAND_ACK"]
    c.received.clear()
    assert c.command(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1) == M.MAV_RESULT_ACCEPTED
    caps = c.last["AUTOPILOT_VERSION"].capabilities
    for bit in (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2, M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
                M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET, M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
                M.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION, M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE):
        assert caps & bit, bit
    assert not caps & M.MAV_PROTOCOL_CAPABILITY_MISSION_INT  # no missions: not advertised


ONBOARD_EXTRA = {  # streams PX4's MAVLINK_MODE_ONBOARD has (mavlink_main.cpp), at their rates
    "HIGHRES_IMU": 50, "ODOMETRY": 30, "ATTITUDE_TARGET": 10, "VFR_HUD": 10, "SERVO_OUTPUT_RAW": 10,
    "NAV_CONTROLLER_OUTPUT": 10, "TIMESYNC": 10, "SCALED_PRESSURE": 1, "GPS_GLOBAL_ORIGIN": 1, "PING": 1,
}


def test_onboard_link_streams_what_mavros_needs(make_ap: Factory) -> None:
    """PX4 src/modules/mavlink/mavlink_main.cpp, Mavlink::configure_streams_to_default,
    MAVLINK_MODE_ONBOARD: HIGHRES_IMU, ODOMETRY, ATTITUDE_TARGET, VFR_HUD, SERVO_OUTPUT_RAW,
    NAV_CONTROLLER_OUTPUT, TIMESYNC (PX4-initiated, tc1 0), SCALED_PRESSURE,
    GPS_GLOBAL_ORIGIN, PING."""
    ap, c = make_ap()
    c.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
    c.step(HZ)
    c.received.clear()
    c.step(HZ * 2)
    for name, hz in ONBOARD_EXTRA.items():
        n = sum(1 for m in c.received if m.get_type() == name)
        assert 2 * hz - 1 <= n <= 2 * hz + 1, (name, n)
    ts = c.last["TIMESYNC"]
    assert ts.tc1 == 0 and ts.ts1 <= ap.time_ns
    od = c.last["ODOMETRY"]
    assert (od.frame_id, od.child_frame_id) == (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_FRD)
    imu = c.last["HIGHRES_IMU"]
    assert abs(imu.zacc + 9.81) < 0.5 and 900 < imu.abs_pressure < 1013.25  # at rest, 488 m AMSL
    assert c.last["GPS_GLOBAL_ORIGIN"].latitude == round(ap.cfg.home_lat_deg * 1e7)


def test_hil_serve_gcs_link_streams_position_at_50_hz() -> None:
    """PX4 ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink: SITL's GCS link raises
    LOCAL_POSITION_NED, GLOBAL_POSITION_INT, ATTITUDE, ATTITUDE_QUATERNION,
    POSITION_TARGET_LOCAL_NED and ATTITUDE_TARGET to 50 Hz (``mavlink stream -r 50``).
    `hil serve`'s own configuration, counted in sim time."""
    p = argparse.ArgumentParser()
    serve.add_arguments(p)
    args = p.parse_args(["--offboard-local-port", "0", "--gcs-local-port", "0", "--quiet"])
    sim = Simulation(SimConfig(), generate_world("open"), seed=0)
    ap = Autopilot(sim, serve.config_from_args(args), seed=0)
    c = LockstepClient(ap, link="gcs")
    try:
        c.step(HZ)
        c.received.clear()
        c.step(HZ)
        for name in ("LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "ATTITUDE", "ATTITUDE_QUATERNION",
                     "POSITION_TARGET_LOCAL_NED", "ATTITUDE_TARGET"):
            n = sum(1 for m in c.received if m.get_type() == name)
            assert 49 <= n <= 51, (name, n)
        assert sum(1 for m in c.received if m.get_type() == "HEARTBEAT") == 1
    finally:
        c.close()
        ap.close()
        sim.close()


def test_parameter_protocol_as_px4_serves_it(make_ap: Factory) -> None:
    """PX4 src/modules/mavlink/mavlink_parameters.cpp, MavlinkParametersManager::handle_message
    and send: _HASH_CHECK (UINT32, index -1 = 65535) before the list, PARAM_SET _HASH_CHECK answered
    by nothing; unknown name "[pm] unknown param" and type mismatch "[pm] param types
    mismatch param", neither answered; no range check; only for this component or 0.  The
    parameters tools read on connect exist."""
    ap, c = make_ap()
    c.send(M.MAVLink_param_request_list_message(1, 0))
    c.service()
    values = [m for m in c.received if m.get_type() == "PARAM_VALUE"]
    assert (values[0].param_id, values[0].param_index, values[0].param_type) == ("_HASH_CHECK", 0xFFFF,
                                                                                 M.MAV_PARAM_TYPE_UINT32)
    names = {v.param_id for v in values[1:]}
    for name in ("SYS_HITL", "SYS_AUTOSTART", "MAV_TYPE", "MAV_SYS_ID", "COM_RC_IN_MODE", "NAV_DLL_ACT",
                 "NAV_RCL_ACT", "COM_DL_LOSS_T", "MPC_XY_CRUISE", "MIS_TAKEOFF_ALT", "RTL_RETURN_ALT",
                 "COM_OBL_RC_ACT", "MPC_LAND_SPEED", "MAV_PROTO_VER"):
        assert name in names, name
    h1 = ap.param_server.hash_value()
    c.received.clear()
    assert c.set_param("_HASH_CHECK", 0.0, M.MAV_PARAM_TYPE_UINT32) is None  # no PARAM_VALUE answers it
    assert all(m.get_type() != "PARAM_VALUE" for m in c.received)
    c.texts.clear()
    assert c.set_param("NO_SUCH_PARAM", 1.0, M.MAV_PARAM_TYPE_REAL32) is None
    assert c.texts == ["[pm] unknown param: NO_SUCH_PARAM"]
    assert c.set_param("MPC_Z_P", 1.0, M.MAV_PARAM_TYPE_INT32) is None
    assert "[pm] param types mismatch param: MPC_Z_P" in c.texts
    pv = c.set_param("MPC_Z_P", 7.5, M.MAV_PARAM_TYPE_REAL32)  # documented range [0.1, 1.5]
    assert pv is not None and pv.param_value == 7.5 and ap.params["MPC_Z_P"] == 7.5
    assert ap.param_server.hash_value() != h1
    c.last.pop("PARAM_VALUE", None)
    c.send(M.MAVLink_param_set_message(1, 5, b"MPC_Z_P", 1.0, M.MAV_PARAM_TYPE_REAL32))  # other component
    c.service()
    assert "PARAM_VALUE" not in c.last and ap.params["MPC_Z_P"] == 7.5


def test_request_protocol_version_answers_protocol_version_in_mavlink2(rig: Any) -> None:
    """PX4 src/modules/mavlink/mavlink_receiver.cpp (MAV_CMD_REQUEST_PROTOCOL_VERSION) and
    mavlink_main.cpp Mavlink::send_protocol_version: PROTOCOL_VERSION (id 300; version =
    current protocol x 100, min 100, max 200), sent as MAVLink 2 even on a MAVLink 1 link,
    then ACCEPTED; a broadcast target (system 0) is fine (evaluate_target_ok)."""
    import struct

    from pymavlink.generator.mavcrc import x25crc

    ap, client = rig()
    client.mav.send(M.MAVLink_command_long_message(0, 0, M.MAV_CMD_REQUEST_PROTOCOL_VERSION, 0, 1, 0, 0, 0, 0, 0, 0),
                    force_mavlink1=True)
    run(ap, [client], 1)
    frames = [d for d in client.raw if d[0] == 0xFD and int.from_bytes(d[7:10], "little") == 300]
    assert len(frames) == 1
    f = frames[0]
    n = f[1]
    crc = x25crc(f[1:10 + n])
    crc.accumulate(bytes([217]))
    assert struct.unpack("<H", f[10 + n:12 + n])[0] == crc.crc
    payload = f[10:10 + n] + bytes(22 - n)  # MAVLink 2 trims trailing zeros
    assert struct.unpack("<HHH", payload[:6]) == (100, 100, 200)  # the link is still on MAVLink 1
    assert any(m.get_type() == "COMMAND_ACK" and m.command == M.MAV_CMD_REQUEST_PROTOCOL_VERSION
               and m.result == M.MAV_RESULT_ACCEPTED for m in client.received)
