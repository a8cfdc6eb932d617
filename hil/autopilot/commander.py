"""Commander: arming state, flight mode (PX4 nav_state) and failsafes.

Pure logic, no sockets and no physics: inputs are the sim time, the estimator/sensor
health and the land detector; outputs are the mode, the arming state, MAV_RESULTs and
events (STATUSTEXT).  This is what the hypothesis state machine tests against a model.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from hil.autopilot.modes import FLYABLE_MODES, MODE_IDS
from hil.autopilot.params import Params

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = mavlink.MAV_RESULT_DENIED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
FAILED = mavlink.MAV_RESULT_FAILED

FORCE_MAGIC = 21196  # PX4: COMPONENT_ARM_DISARM param2 that skips checks

# Modes in which PX4 allows arming (AUTO.LAND / AUTO.RTL do not).
ARMABLE_MODES = frozenset({"POSCTL", "ALTCTL", "OFFBOARD", "AUTO.LOITER", "AUTO.TAKEOFF"})
# Modes that need a valid local position estimate.
NEEDS_POSITION = frozenset({"POSCTL", "AUTO.LOITER", "AUTO.TAKEOFF", "AUTO.RTL"})
# COM_OBL_RC_ACT -> action on offboard loss.  Without an RC link, "Manual" (2) cannot be
# flown: PX4 then falls back further; the emulator lands (documented).
OBL_ACTIONS: dict[int, str] = {
    0: "POSCTL",
    1: "ALTCTL",
    2: "AUTO.LAND",
    3: "AUTO.RTL",
    4: "AUTO.LAND",
    5: "AUTO.LOITER",
    6: "TERMINATE",
    7: "DISARM",
}

SEV_INFO = mavlink.MAV_SEVERITY_INFO
SEV_WARNING = mavlink.MAV_SEVERITY_WARNING
SEV_CRITICAL = mavlink.MAV_SEVERITY_CRITICAL


@dataclass
class Health:
    """Everything the commander needs to know about the estimate and the inputs."""

    imu_ok: bool = False
    gps_ok: bool = False
    baro_ok: bool = False
    attitude_ok: bool = False
    local_position_ok: bool = False
    velocity_ok: bool = False
    altitude_ok: bool = False
    converged: bool = False
    offboard_signal: bool = False  # newest setpoint no older than COM_OF_LOSS_T
    offboard_kind: str | None = None  # "position", "velocity", "acceleration", "attitude", "rates"


EmitFn = Callable[[int, str, int], None]


class Commander:
    def __init__(self, params: Params, boot_mode: str, emit: EmitFn) -> None:
        if boot_mode not in FLYABLE_MODES:
            raise ValueError(f"boot_mode {boot_mode!r} is not one of {sorted(FLYABLE_MODES)}")
        self.params = params
        self.mode = boot_mode
        self.armed = False
        self.failsafe = False
        self.terminated = False
        self._emit = emit
        self.armed_at_ns: int | None = None
        self.landed_since_ns: int | None = None
        self.has_taken_off = False
        self.takeoff_alt_amsl: float | None = None

    # --- helpers ---------------------------------------------------------------------
    def _say(self, now: int, text: str, severity: int = SEV_INFO) -> None:
        self._emit(now, text, severity)

    def _set_mode(self, now: int, name: str, reason: str = "") -> None:
        if name != self.mode:
            self.mode = name
            self._say(now, f"Mode: {name}" + (f" ({reason})" if reason else ""), SEV_INFO)

    def mode_allowed(self, name: str, h: Health) -> str | None:
        """None when ``name`` may be entered now, else the reason it may not."""
        if name not in MODE_IDS:
            return f"unknown mode {name}"
        if name not in FLYABLE_MODES:
            return f"{name} needs an RC link, which the emulator does not have"
        if name in NEEDS_POSITION and not h.local_position_ok:
            return "no valid local position estimate"
        if name in ("ALTCTL", "AUTO.LAND") and not (h.altitude_ok and h.attitude_ok):
            return "no valid altitude estimate"
        if name == "OFFBOARD":
            if not h.offboard_signal:
                return "no offboard signal (setpoints must be streaming)"
            if h.offboard_kind == "position" and not h.local_position_ok:
                return "no valid local position estimate for position setpoints"
            if h.offboard_kind == "velocity" and not h.velocity_ok:
                return "no valid velocity estimate for velocity setpoints"
            if not h.attitude_ok:
                return "no valid attitude estimate"
        return None

    # --- commands --------------------------------------------------------------------
    def request_mode(self, now: int, name: str, h: Health) -> int:
        if name not in MODE_IDS:
            self._say(now, "Mode change denied: unknown mode", SEV_WARNING)
            return DENIED
        why = self.mode_allowed(name, h)
        if why is not None:
            self._say(now, f"Switching to {name} is currently not possible: {why}", SEV_CRITICAL)
            return TEMPORARILY_REJECTED
        self.failsafe = False
        self._set_mode(now, name)
        return ACCEPTED

    def arm(self, now: int, h: Health, force: bool = False) -> int:
        if self.armed:
            return ACCEPTED
        if self.terminated:
            self._say(now, "Arming denied: flight terminated, reboot required", SEV_CRITICAL)
            return DENIED
        if not force:
            reason = self.preflight_failure(h)
            if reason is not None:
                self._say(now, f"Preflight Fail: {reason}", SEV_CRITICAL)
                return DENIED
            if self.mode not in ARMABLE_MODES:
                self._say(now, f"Arming denied: not possible in {self.mode}", SEV_CRITICAL)
                return DENIED
            if self.mode == "OFFBOARD" and not h.offboard_signal:
                self._say(now, "Arming denied: no offboard signal", SEV_CRITICAL)
                return DENIED
        self.armed = True
        self.armed_at_ns = now
        self.has_taken_off = False
        self.landed_since_ns = now
        self._say(now, "Armed by external command" + (" (forced)" if force else ""), SEV_INFO)
        return ACCEPTED

    @staticmethod
    def preflight_failure(h: Health) -> str | None:
        if not h.imu_ok:
            return "accel/gyro sensor unhealthy"
        if not h.baro_ok:
            return "barometer unhealthy"
        if not h.gps_ok:
            return "position sensor (GPS) unhealthy"
        if not h.converged:
            return "ekf2 not ready: estimate not converged"
        return None

    def disarm(self, now: int, landed: bool, force: bool = False, reason: str = "external command") -> int:
        if not self.armed:
            return ACCEPTED
        if not landed and not force:
            self._say(now, "Disarming denied: not landed", SEV_CRITICAL)
            return DENIED
        self.armed = False
        self.armed_at_ns = None
        self._say(now, f"Disarmed by {reason}", SEV_INFO)
        if self.mode in ("AUTO.LAND", "AUTO.TAKEOFF", "AUTO.RTL"):
            self._set_mode(now, "AUTO.LOITER", "after disarm")
        self.failsafe = False
        return ACCEPTED

    def takeoff(self, now: int, h: Health, alt_amsl: float) -> int:
        why = self.mode_allowed("AUTO.TAKEOFF", h)
        if why is not None:
            self._say(now, f"Takeoff denied: {why}", SEV_CRITICAL)
            return TEMPORARILY_REJECTED
        self.takeoff_alt_amsl = alt_amsl
        self.failsafe = False
        self._set_mode(now, "AUTO.TAKEOFF")
        return ACCEPTED

    def land(self, now: int, h: Health) -> int:
        return self.request_mode(now, "AUTO.LAND", h)

    def terminate(self, now: int, reason: str) -> None:
        self._say(now, f"Flight termination: {reason}", SEV_CRITICAL)
        self.terminated = True
        self.armed = False
        self.armed_at_ns = None

    # --- periodic --------------------------------------------------------------------
    def tick(self, now: int, h: Health, landed: bool) -> None:
        p = self.params
        if not self.armed:
            return
        if not landed:
            self.has_taken_off = True
            self.landed_since_ns = None
        elif self.landed_since_ns is None:
            self.landed_since_ns = now
        # Offboard loss (COM_OF_LOSS_T) -> COM_OBL_RC_ACT.
        if self.mode == "OFFBOARD" and not h.offboard_signal:
            action = OBL_ACTIONS.get(int(p["COM_OBL_RC_ACT"]), "AUTO.LOITER")
            self._say(now, f"Failsafe activated: no offboard signal, {action}", SEV_CRITICAL)
            self.failsafe = True
            self._failsafe_to(now, action, h, landed)
            return
        # Loss of the local position estimate in a mode that needs it -> land.
        needs_pos = self.mode in NEEDS_POSITION or (
            self.mode == "OFFBOARD" and h.offboard_kind in ("position", "velocity")
        )
        if needs_pos and not h.local_position_ok:
            self._say(now, "Failsafe activated: no local position, Land", SEV_CRITICAL)
            self.failsafe = True
            self._set_mode(now, "AUTO.LAND", "failsafe")
            return
        # Auto-disarm after landing (COM_DISARM_LAND) or when never taking off (COM_DISARM_PRFLT).
        if landed and self.landed_since_ns is not None:
            dt_s = (now - self.landed_since_ns) * 1e-9
            if self.has_taken_off and p["COM_DISARM_LAND"] > 0 and dt_s >= p["COM_DISARM_LAND"]:
                self.disarm(now, True, reason="auto disarm on land")
            elif (
                not self.has_taken_off
                and p["COM_DISARM_PRFLT"] > 0
                and dt_s >= p["COM_DISARM_PRFLT"]
                and self.mode != "AUTO.TAKEOFF"
            ):
                self.disarm(now, True, reason="auto preflight disarming")

    def _failsafe_to(self, now: int, action: str, h: Health, landed: bool) -> None:
        if action == "DISARM":
            self.disarm(now, True, force=True, reason="failsafe")
            return
        if action == "TERMINATE":
            self.terminate(now, "offboard signal lost")
            return
        # PX4's failsafe fallback: when the chosen action's mode cannot be flown with the
        # estimate at hand, land (Land needs only an altitude estimate; without one PX4
        # would descend blind, which the emulator's Land does too, level with no xy hold).
        target = action if self.mode_allowed(action, h) is None else "AUTO.LAND"
        self._set_mode(now, target, "failsafe")
