"""Model-based test of the commander: arming, modes and failsafes against a small model."""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, rule

from hil.autopilot.commander import (
    ACCEPTED,
    TEMPORARILY_REJECTED,
    Commander,
    Health,
)
from hil.autopilot.modes import FLYABLE_MODES, MODE_IDS
from hil.autopilot.params import Params

pytestmark = pytest.mark.property

# COM_OBL_RC_ACT -> PX4's fallback chain without RC (failsafe/framework.cpp getSelectedAction):
# Position / Altitude / Manual cannot run, so they start at Hold; Hold -> Return -> Land.
OBL_CHAIN = {
    0: ("AUTO.LOITER", "AUTO.RTL", "AUTO.LAND"),
    1: ("AUTO.LOITER", "AUTO.RTL", "AUTO.LAND"),
    2: ("AUTO.LOITER", "AUTO.RTL", "AUTO.LAND"),
    3: ("AUTO.RTL", "AUTO.LAND"),
    4: ("AUTO.LAND",),
    5: ("AUTO.LOITER", "AUTO.RTL", "AUTO.LAND"),
}

health_st = st.builds(
    Health,
    imu_ok=st.booleans(),
    gps_ok=st.booleans(),
    baro_ok=st.booleans(),
    attitude_ok=st.booleans(),
    local_position_ok=st.booleans(),
    velocity_ok=st.booleans(),
    altitude_ok=st.booleans(),
    converged=st.booleans(),
    offboard_signal=st.booleans(),
    offboard_kind=st.sampled_from([None, "position", "velocity", "acceleration"]),
)


def model_mode_ok(name: str, h: Health) -> bool:
    if name in ("MANUAL", "ACRO", "STABILIZED", "RATTITUDE", "POSCTL", "ALTCTL") or name not in FLYABLE_MODES:
        return False  # no RC: PX4's manual modes cannot run
    if name in ("AUTO.LOITER", "AUTO.TAKEOFF", "AUTO.RTL"):
        return h.local_position_ok
    if name == "AUTO.LAND":
        return h.altitude_ok and h.attitude_ok
    if name == "OFFBOARD":
        if not (h.offboard_signal and h.attitude_ok):
            return False
        if h.offboard_kind == "position":
            return h.local_position_ok
        if h.offboard_kind == "velocity":
            return h.velocity_ok
    return True


class CommanderModel(RuleBasedStateMachine):
    @initialize()
    def boot(self) -> None:
        # Auto-disarm timers off here (tested separately): the model has no clock.
        self.params = Params({"COM_DISARM_LAND": -1.0, "COM_DISARM_PRFLT": -1.0})
        self.texts: list[str] = []
        self.cm = Commander(self.params, "AUTO.LOITER", lambda t, s, sev: self.texts.append(s))
        self.t = 0
        self.h = Health()
        self.m_armed = False
        self.m_mode = "AUTO.LOITER"
        self.m_terminated = False

    @rule(h=health_st)
    def change_health(self, h: Health) -> None:
        self.h = h

    @rule()
    def all_healthy(self) -> None:
        self.h = Health(True, True, True, True, True, True, True, True, self.h.offboard_signal, self.h.offboard_kind)

    @rule(flag=st.sampled_from(["imu_ok", "gps_ok", "baro_ok", "attitude_ok", "local_position_ok",
                                "velocity_ok", "altitude_ok", "converged"]))
    def break_one(self, flag: str) -> None:
        setattr(self.h, flag, False)

    @rule(signal=st.booleans(), kind=st.sampled_from([None, "position", "velocity", "acceleration"]))
    def offboard_stream(self, signal: bool, kind: str | None) -> None:
        self.h.offboard_signal = signal
        self.h.offboard_kind = kind if signal else None

    @rule(action=st.integers(0, 7))
    def set_obl(self, action: int) -> None:
        self.params.set("COM_OBL_RC_ACT", action)

    @rule(force=st.booleans())
    def arm(self, force: bool) -> None:
        res = self.cm.arm(self.t, self.h, force)
        h = self.h
        if self.m_armed:
            expect = ACCEPTED
        elif self.m_terminated:
            expect = TEMPORARILY_REJECTED
        elif force:
            expect = ACCEPTED
        else:
            checks = h.imu_ok and h.baro_ok and h.gps_ok and h.converged
            mode_ok = self.m_mode in ("OFFBOARD", "AUTO.LOITER", "AUTO.TAKEOFF")
            offb = self.m_mode != "OFFBOARD" or h.offboard_signal
            expect = ACCEPTED if checks and mode_ok and offb else TEMPORARILY_REJECTED
        assert res == expect, (res, expect, self.m_mode, h)
        if res == ACCEPTED:
            self.m_armed = True
        if res == TEMPORARILY_REJECTED:
            assert self.texts, "a refusal says why (STATUSTEXT)"

    @rule(landed=st.booleans(), force=st.booleans())
    def disarm(self, landed: bool, force: bool) -> None:
        res = self.cm.disarm(self.t, landed, force)
        if self.m_armed and not landed and not force:
            assert res == TEMPORARILY_REJECTED
            return
        assert res == ACCEPTED
        if self.m_armed and self.m_mode in ("AUTO.LAND", "AUTO.TAKEOFF", "AUTO.RTL"):
            self.m_mode = "AUTO.LOITER"
        self.m_armed = False

    @rule(name=st.sampled_from(sorted(MODE_IDS)))
    def request_mode(self, name: str) -> None:
        res = self.cm.request_mode(self.t, name, self.h)
        if model_mode_ok(name, self.h):
            assert res == ACCEPTED
            self.m_mode = name
        else:
            assert res == TEMPORARILY_REJECTED

    @rule(landed=st.booleans(), dt_ms=st.integers(1, 2000))
    def tick(self, landed: bool, dt_ms: int) -> None:
        self.t += dt_ms * 1_000_000
        self.cm.tick(self.t, self.h, landed)
        h = self.h
        if not self.m_armed:
            return
        if self.m_mode == "OFFBOARD" and not h.offboard_signal:
            act = int(self.params["COM_OBL_RC_ACT"])
            if act == 7:
                self.m_armed = False
            elif act == 6:
                self.m_armed = False
                self.m_terminated = True
            else:
                chain = OBL_CHAIN[act]
                self.m_mode = next((m for m in chain if model_mode_ok(m, h)), "AUTO.LAND")
            assert any("no offboard signal" in s for s in self.texts[-3:])
            return
        needs_pos = self.m_mode in ("AUTO.LOITER", "AUTO.TAKEOFF", "AUTO.RTL") or (
            self.m_mode == "OFFBOARD" and h.offboard_kind in ("position", "velocity")
        )
        if needs_pos and not h.local_position_ok:
            self.m_mode = "AUTO.LAND"

    @invariant()
    def agrees_with_model(self) -> None:
        assert self.cm.armed == self.m_armed
        assert self.cm.mode == self.m_mode
        assert self.cm.terminated == self.m_terminated
        assert self.cm.mode in FLYABLE_MODES
        assert not (self.cm.terminated and self.cm.armed)


CommanderModel.TestCase.settings = settings(
    max_examples=150, stateful_step_count=30, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
TestCommanderModel = CommanderModel.TestCase
