"""Parameters, mode encoding, configuration and tlog files."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

from hil.autopilot import AutopilotConfig, AutopilotConfigError, LinkConfig, ParamError
from hil.autopilot.modes import MODE_IDS, decode_custom_mode, encode_custom_mode, mode_from_ids
from hil.autopilot.params import SPECS, Params
from hil.autopilot.telemetry import StreamSchedule, param_from_wire, param_wire_value
from hil.autopilot.tlog import TlogWriter, read_tlog


def test_px4_custom_mode_encoding() -> None:
    assert encode_custom_mode("OFFBOARD") == 6 << 16
    assert encode_custom_mode("AUTO.LOITER") == (4 << 16) | (3 << 24)
    assert encode_custom_mode("AUTO.TAKEOFF") == (4 << 16) | (2 << 24)
    for name in MODE_IDS:
        assert decode_custom_mode(encode_custom_mode(name)) == name
    assert mode_from_ids(6, 0) == "OFFBOARD"
    assert mode_from_ids(4, 6) == "AUTO.LAND"
    assert mode_from_ids(4, 99) is None and mode_from_ids(42, 0) is None


def test_params_px4_defaults_and_checks() -> None:
    p = Params()
    assert p["COM_OF_LOSS_T"] == 1.0 and p["MIS_TAKEOFF_ALT"] == 2.5 and p["SYS_FAILURE_EN"] == 0
    assert p["MPC_XY_VEL_MAX"] == 12.0 and p["MPC_LAND_SPEED"] == 0.7
    assert len(p) == len(SPECS)
    with pytest.raises(ParamError, match="unknown parameter"):
        p.set("NOPE", 1)
    with pytest.raises(ParamError, match="out of range"):
        p.set("COM_OBL_RC_ACT", 9)
    with pytest.raises(ParamError, match="not an integer"):
        p.set("COM_OBL_RC_ACT", 1.5)
    with pytest.raises(ParamError, match="type"):
        p.set("COM_OF_LOSS_T", 2.0, mavlink.MAV_PARAM_TYPE_INT32)
    with pytest.raises(ParamError, match="not finite"):
        p.set("COM_OF_LOSS_T", math.nan)
    assert p["COM_OBL_RC_ACT"] == 0 and p["COM_OF_LOSS_T"] == 1.0  # refused sets change nothing
    assert p.set("COM_OBL_RC_ACT", 4) == 4


def test_bytewise_int_encoding_round_trips() -> None:
    for v in (0, 1, 7, 250):
        w = param_wire_value(v, mavlink.MAV_PARAM_TYPE_INT32)
        assert param_from_wire(w, mavlink.MAV_PARAM_TYPE_INT32) == v
    assert param_wire_value(2.5, mavlink.MAV_PARAM_TYPE_REAL32) == 2.5


def test_config_rejects_unknown_keys_and_bad_values(tmp_path: Path) -> None:
    f = tmp_path / "ap.yaml"
    f.write_text("params: {COM_OF_LOSS_T: 2.0}\nbogus: 1\n")
    with pytest.raises(AutopilotConfigError, match=re.escape(f"{f}: bogus: unknown key")):
        AutopilotConfig.from_yaml(f)
    f.write_text("params: {NOT_A_PARAM: 2.0}\n")
    with pytest.raises(AutopilotConfigError, match=re.escape(f"{f}: params: ") + ".*NOT_A_PARAM"):
        AutopilotConfig.from_yaml(f)
    f.write_text("signing_key_hex: abcd\n")
    with pytest.raises(AutopilotConfigError, match=re.escape(f"{f}: signing_key_hex: ") + ".*32 bytes"):
        AutopilotConfig.from_yaml(f)
    f.write_text("links: [{name: a, local_port: 0, remote_port: 1}, {name: a, local_port: 0, remote_port: 2}]\n")
    with pytest.raises(AutopilotConfigError, match=re.escape(f"{f}: links: ") + ".*unique"):
        AutopilotConfig.from_yaml(f)
    ok = AutopilotConfig()
    assert [(lk.local_port, lk.remote_port) for lk in ok.links] == [(14580, 14540), (18570, 14550)]
    with pytest.raises(ValueError):
        LinkConfig(name="x", local_port=0, remote_port=1, mode="weird")


def test_stream_schedule_rates_in_sim_time() -> None:
    s = StreamSchedule({"A": 50.0, "B": 1.0, "C": 0.0})
    counts = {"A": 0, "B": 0, "C": 0}
    for tick in range(250):  # one second at 250 Hz
        for name in s.due(tick * 4_000_000):
            counts[name] += 1
    assert counts == {"A": 50, "B": 1, "C": 0}
    s.set_interval_us("A", -1, 0)
    assert s.due(10**10) == ["B"]
    s.set_interval_us("A", 0, 0)  # back to the default
    assert "A" in s.interval_ns


def test_tlog_roundtrip_and_truncated_tail(tmp_path: Path) -> None:
    mav = mavlink.MAVLink(None, 1, 1)
    pkts = [
        mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(mav),
        mavlink.MAVLink_statustext_message(6, b"hello").pack(mav),
    ]
    path = tmp_path / "x.tlog"
    w = TlogWriter(path, flush_every=1)
    w.write(1_000_000, pkts[0])
    w.write(2_500_000, pkts[1])
    # Without close: flushed records are readable (the process could die here).
    assert [(t, bytes(b)) for t, b in read_tlog(path)] == [(1000, pkts[0]), (2500, pkts[1])]
    w.close()
    data = path.read_bytes()
    path.write_bytes(data[:-3])  # a torn last record is dropped, not an error
    assert len(list(read_tlog(path))) == 1
