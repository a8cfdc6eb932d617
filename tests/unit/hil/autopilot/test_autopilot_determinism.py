"""Lockstep determinism: same seed, same input at the same sim times -> same flight, bit for bit."""

from __future__ import annotations

import hashlib
import math
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as M

from hil.autopilot.tlog import read_tlog

# The make_ap fixture (conftest.py): factory(seed=..., key=..., **config) -> (Autopilot, LockstepClient).
Factory = Any


def _fly(make_ap: Factory, seed: int, tmp_path, tag: str) -> tuple[str, list[bytes]]:
    ap, c = make_ap(seed=seed, tlog_path=tmp_path / f"{tag}.tlog")
    h = hashlib.sha256()
    c.step(250 * 2)
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert c.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == M.MAV_RESULT_ACCEPTED
    for _ in range(250 * 4):
        c.step()
        st = ap.sim.true_state()
        h.update(np.asarray(st.position_enu_m).tobytes() + np.asarray(st.quat_xyzw).tobytes())
        h.update(ap.motor_cmd.tobytes())
    ap.close()
    recs = [pkt for _t, pkt in read_tlog(tmp_path / f"{tag}.tlog")]
    return h.hexdigest(), recs


def test_same_seed_same_flight_and_same_bytes(make_ap: Factory, tmp_path) -> None:
    d1, r1 = _fly(make_ap, 5, tmp_path, "a")
    d2, r2 = _fly(make_ap, 5, tmp_path, "b")
    assert d1 == d2
    # Every telemetry packet (unsigned) is identical too, except the MAVLink sequence byte,
    # which is the same as well because the same packets were sent in the same order.
    assert r1 == r2 and len(r1) > 500
    d3, _ = _fly(make_ap, 6, tmp_path, "c")
    assert d3 != d1
