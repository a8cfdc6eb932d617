"""Controller properties on the real vehicle simulation: hover hold, velocity steps, no NaN."""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as M

from hil.autopilot import Autopilot, AutopilotConfig, LinkConfig
from hil.autopilot.testing import LockstepClient
from vehicle import frames
from vehicle.sim import SimConfig, Simulation
from vehicle.worlds import generate_world

pytestmark = [pytest.mark.property, pytest.mark.slow]
VEL_ONLY = 0b0000_1101_1100_0111
HZ = 250


@contextmanager
def hovering(seed: int) -> Iterator[tuple[Simulation, Autopilot, LockstepClient]]:
    """Arm after the estimator converged, take off to 2 m, settle: a hovering vehicle."""
    sim = Simulation(SimConfig(), generate_world("open"), seed=seed)
    cfg = AutopilotConfig(links=[LinkConfig(name="offboard", local_port=0, remote_port=9)],
                          params={"MIS_TAKEOFF_ALT": 2.0}, stream_rates_hz={"ATTITUDE": 0, "ATTITUDE_QUATERNION": 0})
    ap = Autopilot(sim, cfg, seed=seed)
    c = LockstepClient(ap)
    try:
        c.step(HZ * 2)
        assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        assert c.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == M.MAV_RESULT_ACCEPTED
        c.wait(lambda: ap.mode == "AUTO.LOITER", 8.0, "take-off")
        c.step(HZ * 3)
        yield sim, ap, c
    finally:
        c.close()
        ap.close()
        sim.close()


def truth_ned(sim: Simulation, ap: Autopilot) -> tuple[np.ndarray, np.ndarray]:
    s = sim.true_state()
    return frames.enu_to_ned(np.asarray(s.position_enu_m) - ap.origin_enu), frames.enu_to_ned(s.velocity_enu_mps)


def finite(ap: Autopilot) -> bool:
    e = ap.estimate
    return bool(np.all(np.isfinite(ap.motor_cmd)) and np.all(np.isfinite(e.position_ned))
                and np.all(np.isfinite(e.velocity_ned)) and np.all(np.isfinite(e.R)))


SETTINGS = settings(max_examples=3, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@SETTINGS
@given(seed=st.integers(0, 10_000))
def test_hover_holds_position_within_10_cm(seed: int) -> None:
    with hovering(seed) as (sim, ap, c):
        c.step(HZ * 6)  # let the take-off transient (a few cm of drift at lift-off) die out
        hold = np.asarray(ap.navigator.hold_pos, dtype=float)
        truth, est = [], []
        for _ in range(HZ * 5):
            c.step()
            assert finite(ap)
            truth.append(truth_ned(sim, ap)[0])
            est.append(ap.estimate.position_ned.copy())
        tr, es = np.array(truth), np.array(est)
        # The vehicle stays within 0.1 m of where it holds (truth about its mean), and the
        # estimate it controls stays near the hold setpoint (the position sensor's noise is
        # 10 cm, 1 sigma, at 10 Hz, so the estimate itself wanders by a few cm).
        assert float(np.max(np.linalg.norm(tr - tr.mean(axis=0), axis=1))) < 0.1
        err = np.linalg.norm(es - hold, axis=1)
        assert float(np.sqrt(np.mean(err**2))) < 0.1 and float(np.max(err)) < 0.15
        assert ap.mode == "AUTO.LOITER" and not ap.landed


@SETTINGS
@given(seed=st.integers(0, 10_000), speed=st.floats(0.5, 3.0), heading=st.floats(-math.pi, math.pi),
       vz=st.floats(-0.5, 0.5))
def test_velocity_step_settles_without_large_overshoot(seed: int, speed: float, heading: float, vz: float) -> None:
    with hovering(seed) as (sim, ap, c):
        v_sp = np.array([speed * math.cos(heading), speed * math.sin(heading), vz])

        def send() -> None:
            c.send(M.MAVLink_set_position_target_local_ned_message(
                ap.time_boot_ms, 1, 1, M.MAV_FRAME_LOCAL_NED, VEL_ONLY, 0, 0, 0, *v_sp, 0, 0, 0, 0.0, 0))

        send()
        c.service()
        assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0) == M.MAV_RESULT_ACCEPTED
        along = []
        u = v_sp / float(np.linalg.norm(v_sp))
        for k in range(HZ * 4):
            if k % 12 == 0:
                send()  # ~20 Hz stream
            c.step()
            assert finite(ap)
            along.append(float(np.dot(truth_ned(sim, ap)[1], u)))
        target = float(np.linalg.norm(v_sp))
        # Overshoot bounded (PX4's default velocity gains overshoot a little), and settled
        # within 15 % (+ 0.1 m/s) at the end of the 4 s step.
        assert max(along) <= 1.3 * target + 0.1, (max(along), target)
        assert abs(along[-1] - target) <= 0.15 * target + 0.1, (along[-1], target)
        assert ap.mode == "OFFBOARD"


@settings(max_examples=3, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.lists(st.floats(allow_nan=False, allow_infinity=False, min_value=-1e4, max_value=1e4),
                     min_size=9, max_size=9),
       mask=st.sampled_from([0b0000_1101_1111_1000, VEL_ONLY, 0b0000_1100_0011_1111, 0b0000_0101_1100_0111]))
def test_extreme_setpoints_never_nan_and_stay_limited(data: list[float], mask: int) -> None:
    with hovering(1) as (sim, ap, c):
        c.send(M.MAVLink_set_position_target_local_ned_message(
            ap.time_boot_ms, 1, 1, M.MAV_FRAME_LOCAL_NED, mask, *data, 0.3, 0.5))
        c.service()
        c.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0)
        for k in range(HZ * 2):
            if k % 12 == 0:
                c.send(M.MAVLink_set_position_target_local_ned_message(
                    ap.time_boot_ms, 1, 1, M.MAV_FRAME_LOCAL_NED, mask, *data, 0.3, 0.5))
            c.step()
            assert finite(ap)
            _, v = truth_ned(sim, ap)
            assert float(np.linalg.norm(v[0:2])) <= ap.params["MPC_XY_VEL_MAX"] + 3.0
            r = frames.quat_xyzw_to_matrix(sim.true_state().quat_xyzw)
            assert r[2, 2] > math.cos(math.radians(ap.params["MPC_TILTMAX_AIR"] + 20))  # tilt limited
