"""Fuzzing the MAVLink input: random bytes, and packets built from the dialect's own field
types (with NaN/inf floats, random ids, other targets).  The emulator must never crash,
must keep its invariants, and bad fields must not change its state."""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as M

from hil.autopilot import Autopilot, AutopilotConfig, LinkConfig
from hil.autopilot.modes import FLYABLE_MODES
from hil.autopilot.params import SPEC_BY_NAME
from hil.autopilot.testing import LockstepClient
from vehicle.sim import SimConfig, Simulation
from vehicle.worlds import generate_world

pytestmark = pytest.mark.property

INT_RANGES = {
    "uint8_t": (0, 2**8 - 1), "int8_t": (-(2**7), 2**7 - 1),
    "uint16_t": (0, 2**16 - 1), "int16_t": (-(2**15), 2**15 - 1),
    "uint32_t": (0, 2**32 - 1), "int32_t": (-(2**31), 2**31 - 1),
    "uint64_t": (0, 2**64 - 1), "int64_t": (-(2**63), 2**63 - 1),
}
SPECIAL_FLOATS = st.sampled_from([math.nan, math.inf, -math.inf, 0.0, 1.0, -1.0, 1e30, 21196.0])
FLOAT32 = st.one_of(st.floats(width=32, allow_nan=True, allow_infinity=True), SPECIAL_FLOATS)
MSG_CLASSES = sorted(M.mavlink_map.values(), key=lambda c: c.msgname)
HANDLED = sorted(
    (M.mavlink_map[i] for i in (
        M.MAVLINK_MSG_ID_COMMAND_LONG, M.MAVLINK_MSG_ID_COMMAND_INT, M.MAVLINK_MSG_ID_PARAM_SET,
        M.MAVLINK_MSG_ID_PARAM_REQUEST_READ, M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED,
        M.MAVLINK_MSG_ID_TIMESYNC, M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST)),
    key=lambda c: c.msgname,
)


def field_strategy(name: str, ftype: str, n: int) -> st.SearchStrategy[Any]:
    if name == "target_system":
        return st.sampled_from([0, 1, 2, 255])
    if ftype == "char":
        return st.binary(max_size=n)
    if ftype == "float":
        base: st.SearchStrategy[Any] = FLOAT32
    elif ftype == "double":
        base = st.floats(allow_nan=True, allow_infinity=True)
    else:
        lo, hi = INT_RANGES[ftype]
        base = st.one_of(st.integers(lo, hi), st.sampled_from([lo, hi, 0, 1]))
    return st.lists(base, min_size=n, max_size=n) if n > 0 else base


@st.composite
def packets(draw: st.DrawFn, classes: list[Any]) -> bytes:
    cls = draw(st.sampled_from(classes))
    # array_lengths follow the wire order (ordered_fieldnames); fieldtypes follow fieldnames
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    args = [draw(field_strategy(f, t, lengths[f])) for f, t in zip(cls.fieldnames, cls.fieldtypes, strict=True)]
    msg = cls(*args)
    mav = M.MAVLink(None, srcSystem=draw(st.integers(1, 255)), srcComponent=draw(st.integers(0, 255)))
    return bytes(msg.pack(mav))


@pytest.fixture(scope="module")
def rig() -> Iterator[tuple[Simulation, Autopilot, LockstepClient]]:
    sim = Simulation(SimConfig(), generate_world("open"), seed=0)
    ap = Autopilot(sim, AutopilotConfig(links=[LinkConfig(name="offboard", local_port=0, remote_port=9)]), seed=0)
    c = LockstepClient(ap)
    yield sim, ap, c
    c.close()
    ap.close()
    sim.close()


def check_invariants(ap: Autopilot) -> None:
    assert ap.mode in FLYABLE_MODES
    for name, value in ap.params.items():  # PX4 does not enforce ranges on PARAM_SET
        spec = SPEC_BY_NAME[name]
        assert math.isfinite(value) and (spec.type != M.MAV_PARAM_TYPE_INT32 or value == int(value))
    ap.step()
    assert np.all(np.isfinite(ap.motor_cmd)) and np.all((ap.motor_cmd >= 0) & (ap.motor_cmd <= 1))
    assert np.all(np.isfinite(ap.estimate.position_ned))


FUZZ = settings(max_examples=100, deadline=None, suppress_health_check=list(HealthCheck))


@FUZZ
@given(chunks=st.lists(st.one_of(st.binary(max_size=300), st.binary(max_size=280).map(lambda b: b"\xfd" + b)),
                       min_size=1, max_size=5))
def test_random_bytes_never_crash_or_change_state(rig: Any, chunks: list[bytes]) -> None:
    _sim, ap, c = rig
    before = (ap.armed, ap.mode, dict(ap.params))
    for data in chunks:
        c.send_raw(data)
    c.service()
    assert (ap.armed, ap.mode, dict(ap.params)) == before
    check_invariants(ap)


@FUZZ
@given(pkt=packets(MSG_CLASSES), garble=st.booleans(), cut=st.integers(0, 20))
def test_dialect_packets_keep_invariants(rig: Any, pkt: bytes, garble: bool, cut: int) -> None:
    _sim, ap, c = rig
    bad_crc_before = ap.counters["bad_crc"]
    if garble and len(pkt) > 12:
        pkt = pkt[:-2] + bytes([pkt[-2] ^ 0xFF, pkt[-1]])  # break the CRC
    c.send_raw(pkt[: len(pkt) - cut] if cut else pkt)
    c.service()
    if garble and not cut and len(pkt) > 12:
        assert ap.counters["bad_crc"] == bad_crc_before + 1
    check_invariants(ap)


@FUZZ
@given(data=st.data())
def test_nan_and_out_of_range_fields_change_nothing(rig: Any, data: st.DataObject) -> None:
    _sim, ap, c = rig
    nan = data.draw(st.sampled_from([math.nan, math.inf, -math.inf, 1e38]))
    kind = data.draw(st.sampled_from(["arm", "mode", "mode_int", "param", "setpoint", "interval", "attitude"]))
    before = (ap.armed, ap.mode, dict(ap.params), ap.offboard_last_ns, ap.commander.takeoff_target)
    if kind == "arm":
        msg: Any = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, nan, 21196, 0, 0, 0, 0, 0)
    elif kind == "mode":
        msg = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, nan, 0, 0, 0, 0, 0)
    elif kind == "mode_int":
        msg = M.MAVLink_command_int_message(1, 1, M.MAV_FRAME_GLOBAL, M.MAV_CMD_DO_SET_MODE, 0, 0, 1, nan, 2, 0, 0, 0, 0)
    elif kind == "param":
        name = data.draw(st.sampled_from(sorted(n for n, sp in SPEC_BY_NAME.items() if sp.type == M.MAV_PARAM_TYPE_REAL32)))
        bad = nan if not math.isfinite(nan) else math.inf  # PX4 takes any finite value (no range check)
        msg = M.MAVLink_param_set_message(1, 1, name.encode(), bad, SPEC_BY_NAME[name].type)
    elif kind == "setpoint":
        used = {0b0000_1101_1111_1000: (0, 1, 2), 0b0000_1101_1100_0111: (3, 4, 5), 0b0000_1001_1100_0111: (3, 4, 5, 9),
                0b0000_1100_0011_1111: (6, 7, 8)}
        mask = data.draw(st.sampled_from(sorted(used)))
        vals = [0.0] * 10
        vals[data.draw(st.sampled_from(used[mask]))] = nan  # a field the mask says is used
        msg = M.MAVLink_set_position_target_local_ned_message(0, 1, 1, M.MAV_FRAME_LOCAL_NED, mask, *vals, 0.0)
    elif kind == "attitude":
        q = [1.0, 0.0, 0.0, 0.0]
        thrust = 0.5
        which = data.draw(st.integers(0, 4))
        if which < 4:
            q[which] = nan
        else:
            thrust = nan
        msg = M.MAVLink_set_attitude_target_message(0, 1, 1, 0, q, 0, 0, 0, thrust)
    else:
        msg = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, nan, nan, 0, 0, 0, 0, 0)
    c.send(msg)
    c.service()
    after = (ap.armed, ap.mode, dict(ap.params), ap.offboard_last_ns, ap.commander.takeoff_target)
    assert after == before
    check_invariants(ap)


@pytest.fixture(scope="module")
def strays() -> Iterator[list[Any]]:
    import socket

    socks = []
    for _ in range(3):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        socks.append(s)
    yield socks
    for s in socks:
        s.close()


@FUZZ
@given(data=st.data())
def test_other_ports_never_take_the_partner(rig: Any, strays: list[Any], data: st.DataObject) -> None:
    """PX4 src/modules/mavlink/mavlink_receiver.cpp, MavlinkReceiver::run: the partner is fixed
    once; random bytes and dialect packets from other ports never move the stream, random
    bytes change nothing, and the heartbeat keeps coming."""
    _sim, ap, c = rig
    partner = ap.links["offboard"].remote
    assert partner == ("127.0.0.1", c.port)
    before = (ap.armed, ap.mode, dict(ap.params))
    dest = ("127.0.0.1", ap.links["offboard"].local_port)
    chunks = data.draw(st.lists(st.one_of(st.binary(min_size=1, max_size=300), packets(MSG_CLASSES)), min_size=1,
                                max_size=5))
    only_random = True
    for chunk in chunks:
        data.draw(st.sampled_from(strays)).sendto(chunk, dest)
        only_random = only_random and chunk[:1] not in (b"\xfd", b"\xfe")
    c.service()
    assert ap.links["offboard"].remote == partner
    if only_random:
        assert (ap.armed, ap.mode, dict(ap.params)) == before
    check_invariants(ap)


def test_thousands_of_stray_datagrams_keep_partner_heartbeat_and_state() -> None:
    """The CI-sized run of ``python -m hil.autopilot.fuzzbench`` (docs/autopilot.md records the
    100,000-datagram run): 3,000 datagrams from 4 other ports."""
    from hil.autopilot.fuzzbench import run_fuzz

    r = run_fuzz(3000, ports=4, seed=1)
    assert r.datagrams == 3000 and r.partner_kept and r.state_kept
    assert r.heartbeats >= int(r.sim_s)
