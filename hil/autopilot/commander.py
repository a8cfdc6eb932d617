"""Commander: arming state, flight mode (PX4 nav_state) and failsafes.

Pure logic, no sockets and no physics: inputs are the sim time, the estimator/sensor
health and the land detector; outputs are the mode, the arming state, MAV_RESULTs and
events (STATUSTEXT).  This is what the hypothesis state machine tests against a model.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from hil.autopilot.modes import (
    FLYABLE_MODES,
    MODE_IDS,
    SET_MODE_AUTO_SUBS,
    MainMode,
    mode_from_base_mode,
    mode_from_ids,
)
from hil.autopilot.params import Params

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = mavlink.MAV_RESULT_DENIED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
FAILED = mavlink.MAV_RESULT_FAILED

FORCE_MAGIC = 21196  # PX4: COMPONENT_ARM_DISARM param2 that forces a disarm (checks still run on arm)

# Modes in which PX4 allows arming without RC: mode_req_prevent_arming is set for AUTO.LAND
# and AUTO.RTL (commander/ModeUtil/mode_requirements.cpp), POSCTL/ALTCTL need manual control.
ARMABLE_MODES = frozenset({"OFFBOARD", "AUTO.LOITER", "AUTO.TAKEOFF"})
# Modes that need a valid local position estimate.
NEEDS_POSITION = frozenset({"POSCTL", "AUTO.LOITER", "AUTO.TAKEOFF", "AUTO.RTL"})
# COM_OBL_RC_ACT -> the failsafe action PX4 starts from (commander/failsafe/failsafe.cpp,
# ``Failsafe::fromOffboardLossActParam``): 0 Position, 1 Altitude, 2 Manual (Stabilized),
# 3 Return, 4 Land, 5 Hold, 6 Terminate, 7 Disarm.
OBL_ACTIONS: dict[int, str] = {
    0: "POSCTL",
    1: "ALTCTL",
    2: "STABILIZED",
    3: "AUTO.RTL",
    4: "AUTO.LAND",
    5: "AUTO.LOITER",
    6: "TERMINATE",
    7: "DISARM",
}
# PX4's fallback chain when the action's mode cannot run (commander/failsafe/framework.cpp,
# ``FailsafeBase::getSelectedAction``: FallbackPosCtrl -> FallbackAltCtrl -> FallbackStab ->
# Hold -> RTL -> Land -> Descend -> Terminate).  Without RC the manual modes cannot run, so
# Position ends in Hold.  The emulator's Land stands in for Descend (it needs only altitude).
FALLBACK_CHAIN: tuple[str, ...] = ("POSCTL", "ALTCTL", "STABILIZED", "AUTO.LOITER", "AUTO.RTL", "AUTO.LAND")
# The modes PX4 flags as needing manual control (mode_req_manual_control).
MANUAL_MODES = frozenset({"MANUAL", "STABILIZED", "ACRO", "RATTITUDE", "POSCTL", "ALTCTL"})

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


@dataclass
class TakeoffTarget:
    """Where NAV_TAKEOFF goes (navigator's takeoff triplet): AMSL altitude, NED xy, yaw."""

    alt_amsl: float
    xy: tuple[float, float] | None = None  # None: straight up
    yaw: float = math.nan  # NaN: keep the heading


EmitFn = Callable[[int, str, int], None]


class Commander:
    """The arming state, the flight mode and the failsafes (PX4's commander).

    Owns ``armed``, ``mode`` and the failsafe / termination / lockdown flags and decides every
    arm, mode and take-off/land request (a MAV_RESULT). It reads only what it is handed (sim
    time, ``Health``, landed) and the parameters; it never touches sockets, the estimator, the
    controllers or the physics, and speaks only through ``emit`` (STATUSTEXT).
    """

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
        self.takeoff_target: TakeoffTarget | None = None
        self.lockdown = False  # DO_FLIGHTTERMINATION param1 > 1.5: motors off, armed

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
        if name in MANUAL_MODES:
            return "no RC (manual control) available"
        if name not in FLYABLE_MODES:
            return f"{name} is not available"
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
        """Arm; a refusal is TEMPORARILY_REJECTED (PX4 Commander: TRANSITION_DENIED).

        ``force`` skips the checks; PX4 never does that for an external command
        (``arm(reason, cmd.from_external || !forced)``), so the MAVLink path never sets it.
        """
        if self.armed:
            return ACCEPTED
        if self.terminated:
            self._say(now, "Arming denied: flight terminated, reboot required", SEV_CRITICAL)
            return TEMPORARILY_REJECTED
        if not force:
            reason = self.preflight_failure(h)
            if reason is not None:
                self._say(now, f"Preflight Fail: {reason}", SEV_CRITICAL)
                return TEMPORARILY_REJECTED
            if self.mode not in ARMABLE_MODES:
                why = self.mode_allowed(self.mode, h) or "mode not armable"
                self._say(now, f"Arming denied: {self.mode}: {why}", SEV_CRITICAL)
                return TEMPORARILY_REJECTED
            if self.mode == "OFFBOARD" and not h.offboard_signal:
                self._say(now, "Arming denied: no offboard signal", SEV_CRITICAL)
                return TEMPORARILY_REJECTED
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
            return TEMPORARILY_REJECTED
        self.armed = False
        self.armed_at_ns = None
        self._say(now, f"Disarmed by {reason}", SEV_INFO)
        # PX4 Commander::disarm: "Switch back to Hold mode after autonomous landing"
        # (any auto mode -> AUTO.LOITER; OFFBOARD stays).
        if self.mode.startswith("AUTO.") and self.mode != "AUTO.LOITER":
            self._set_mode(now, "AUTO.LOITER", "after disarm")
        self.failsafe = False
        return ACCEPTED

    def takeoff(self, now: int, h: Health, target: TakeoffTarget | None) -> int:
        """AUTO.TAKEOFF to ``target`` (None: MIS_TAKEOFF_ALT above the current altitude)."""
        why = self.mode_allowed("AUTO.TAKEOFF", h)
        if why is not None:
            self._say(now, f"Switching to AUTO.TAKEOFF is currently not possible: {why}", SEV_CRITICAL)
            return TEMPORARILY_REJECTED
        self.takeoff_target = target
        self.failsafe = False
        self._set_mode(now, "AUTO.TAKEOFF")
        return ACCEPTED

    def land(self, now: int, h: Health) -> int:
        return self.request_mode(now, "AUTO.LAND", h)

    # --- MAVLink commands as PX4's Commander::handle_command answers them ----------------
    def handle_set_mode(self, now: int, p: list[float], h: Health) -> int:
        """VEHICLE_CMD_DO_SET_MODE (param1 base mode, param2 main, param3 sub): custom modes;
        AUTO sub-mode 0 is MISSION; unsupported AUTO sub-modes "Unsupported auto mode";
        base-mode-only requests mapped; a mode that cannot run TEMPORARILY_REJECTED; no mode
        to change to (an unknown main mode) ACCEPTED with no change."""
        if not all(math.isfinite(v) for v in p[0:3]):
            return DENIED
        base, main, sub = (int(v) & 0xFF for v in p[0:3])
        if base & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            if main == MainMode.AUTO:
                if sub == 0:
                    name: str | None = "AUTO.MISSION"
                elif sub in SET_MODE_AUTO_SUBS:
                    name = mode_from_ids(main, sub)
                else:
                    self._say(now, "Unsupported auto mode", SEV_CRITICAL)
                    return TEMPORARILY_REJECTED
            else:
                name = mode_from_ids(main, 0)
        else:
            name = mode_from_base_mode(base)
        if name is None:
            return ACCEPTED  # PX4: TRANSITION_NOT_CHANGED -> ACCEPTED
        res = self.request_mode(now, name, h)
        if res == ACCEPTED and name == "AUTO.TAKEOFF":
            self.takeoff_target = None
        return res

    def handle_arm_disarm(self, now: int, p: list[float], h: Health, landed: bool) -> int:
        """VEHICLE_CMD_COMPONENT_ARM_DISARM: param1 rounded (other than 0/1: unsupported);
        21196 in param2 forces a disarm only, an external arm always runs the checks
        (``arm(reason, cmd.from_external || !forced)``); a refusal is TEMPORARILY_REJECTED."""
        action = round(p[0]) if math.isfinite(p[0]) else -1
        if action not in (0, 1):
            self._say(now, f"Unsupported ARM_DISARM param: {p[0]:.3f}", SEV_CRITICAL)
            return UNSUPPORTED
        forced = math.isfinite(p[1]) and round(p[1]) == FORCE_MAGIC
        if action == 1:
            return self.arm(now, h, force=False)
        return self.disarm(now, landed, forced)

    def handle_flight_termination(self, now: int, p1: float) -> int:
        """VEHICLE_CMD_DO_FLIGHTTERMINATION: > 1.5 lockdown (motors off), > 0.5 terminate,
        else clear both; ACCEPTED."""
        if not math.isfinite(p1):
            return DENIED
        if p1 > 1.5:
            if not self.lockdown:
                self._say(now, "Lockdown: motors off", SEV_CRITICAL)
            self.lockdown = True
        elif p1 > 0.5:
            if not self.terminated:
                self.terminate(now, "commanded")
        else:
            self.lockdown = False
            self.clear_termination(now)
        return ACCEPTED

    def set_mode_internal(self, now: int, name: str, reason: str = "") -> None:
        """A mode change the autopilot itself makes (navigator: takeoff complete, ...)."""
        self._set_mode(now, name, reason)

    def clear_termination(self, now: int) -> None:
        """DO_FLIGHTTERMINATION param1 0: PX4 clears force_failsafe and lockdown."""
        if self.terminated:
            self._say(now, "Flight termination cleared", SEV_WARNING)
        self.terminated = False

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
            action = OBL_ACTIONS.get(int(p["COM_OBL_RC_ACT"]), "POSCTL")
            target = self.fallback(action, h)
            self._say(now, f"Failsafe activated: no offboard signal, {_ACTION_TEXT.get(target, target)}", SEV_CRITICAL)
            self.failsafe = True
            self._failsafe_to(now, target)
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
                self.disarm(now, True, reason="landing")
            elif (
                not self.has_taken_off
                and p["COM_DISARM_PRFLT"] > 0
                and dt_s >= p["COM_DISARM_PRFLT"]
                and self.mode != "AUTO.TAKEOFF"
            ):
                self.disarm(now, True, reason="auto preflight disarming")

    def fallback(self, action: str, h: Health) -> str:
        """The action PX4 ends up taking: ``action``, or the next in FALLBACK_CHAIN that can run."""
        if action in ("DISARM", "TERMINATE"):
            return action
        chain = FALLBACK_CHAIN[FALLBACK_CHAIN.index(action):] if action in FALLBACK_CHAIN else (action,)
        for mode in chain:
            if self.mode_allowed(mode, h) is None:
                return mode
        # Descend (not a separate mode here): Land, which needs only an altitude estimate,
        # and without one descends level with no xy hold.
        return "AUTO.LAND"

    def _failsafe_to(self, now: int, action: str) -> None:
        if action == "DISARM":
            self.disarm(now, True, force=True, reason="failsafe")
            return
        if action == "TERMINATE":
            self.terminate(now, "offboard signal lost")
            return
        self._set_mode(now, action, "failsafe")


_ACTION_TEXT = {
    "AUTO.LOITER": "Hold",
    "AUTO.RTL": "Return",
    "AUTO.LAND": "Land",
    "DISARM": "Disarm",
    "TERMINATE": "Terminate",
}
