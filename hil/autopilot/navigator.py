"""Navigator: the setpoints of the autonomous modes, as PX4's navigator module makes them
(src/modules/navigator/: loiter.cpp, takeoff.cpp, land.cpp, rtl.cpp, and navigator_main.cpp
for NAV_TAKEOFF / DO_REPOSITION), plus OFFBOARD's pass-through.  Pure logic: it reads the
estimate, the commander's mode and the parameters; it writes nothing but its own state and
the mode change at the end of a take-off."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from hil.autopilot.commander import SEV_CRITICAL, SEV_INFO, Commander, TakeoffTarget
from hil.autopilot.config import AutopilotConfig
from hil.autopilot.control import Setpoint
from hil.autopilot.estimator import Estimate
from hil.autopilot.params import Params
from hil.autopilot.telemetry import geodetic_to_ne
from vehicle import frames

EmitFn = Callable[[int, str, int], None]


class Navigator:
    def __init__(self, cfg: AutopilotConfig, params: Params, commander: Commander, emit: EmitFn) -> None:
        self.cfg = cfg
        self.params = params
        self.commander = commander
        self._emit = emit
        self.home_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.hold_pos: np.ndarray | None = None
        self.hold_yaw = 0.0
        self.sp_type: str | None = None  # PX4 position_setpoint type: "takeoff", "land" or None
        self._mode_seen = commander.mode
        self._rtl_phase = 0
        self._reposition: tuple[np.ndarray, float] | None = None  # DO_REPOSITION awaiting AUTO.LOITER

    # --- mode changes and hold
    def follow_mode(self, est: Estimate) -> None:
        """Reset the mode's state when the commander changed mode since the last call."""
        if self.commander.mode != self._mode_seen:
            self.on_mode_change(self.commander.mode, est)

    def on_mode_change(self, mode: str, est: Estimate) -> None:
        self._mode_seen = mode
        self.hold_pos = est.position_ned.copy()
        self.hold_yaw = est.yaw
        self._rtl_phase = 0
        self.sp_type = None
        if mode == "AUTO.LAND":
            self.hold_pos = self.braking_stop(est)
        if mode == "AUTO.LOITER" and self._reposition is not None:
            self.hold_pos, ryaw = self._reposition
            if math.isfinite(ryaw):
                self.hold_yaw = ryaw
        self._reposition = None

    def braking_stop(self, est: Estimate) -> np.ndarray:
        """Where a multirotor moving at the estimate's velocity comes to rest: PX4
        navigator_main.cpp, ``Navigator::preproject_stop_point``, which land.cpp
        (``Land::on_activation``) applies to the land point of a rotary wing so that the vehicle
        does not overshoot and fly back while it descends. The distance is
        ``math::trajectory::computeBrakingDistanceFromVelocity`` (lib/mathlib/math/TrajMath.hpp)
        with accel MPC_ACC_HOR and accel_delay_max = 0.6 MPC_JERK_AUTO, i.e.
        v (v / (2 MPC_ACC_HOR) + 0.6 s), along the course over ground."""
        vn, ve = float(est.velocity_ned[0]), float(est.velocity_ned[1])
        v = math.hypot(vn, ve)
        pos = est.position_ned.copy()
        if v <= 0.0 or not math.isfinite(v):
            return pos
        dist = v * (v / (2.0 * self.params["MPC_ACC_HOR"]) + 0.6)
        pos[0] += dist * vn / v
        pos[1] += dist * ve / v
        return pos

    def forget_hold(self) -> None:
        """Disarmed: the next hold starts where the vehicle is then."""
        self.hold_pos = None

    def _hold(self, est: Estimate) -> tuple[np.ndarray, float]:
        if self.hold_pos is None:
            self.hold_pos = est.position_ned.copy()
            self.hold_yaw = est.yaw
        return self.hold_pos, self.hold_yaw

    # --- the setpoint of the current mode
    def setpoint(self, t: int, est: Estimate, landed: bool, position_ok: bool,
                 offboard_sp: Setpoint | None) -> tuple[Setpoint, float | None]:
        """(setpoint, maximum climb rate or None) for the commander's mode now."""
        mode = self.commander.mode
        p = self.params
        hold, hyaw = self._hold(est)
        sp = Setpoint(yaw=hyaw)
        self.sp_type = None
        if mode == "AUTO.LOITER":
            sp.position = hold.copy()
            return sp, None
        if mode == "AUTO.TAKEOFF":
            return self._takeoff_setpoint(t, est, landed, sp, hold), p["MPC_TKO_SPEED"]
        if mode == "AUTO.LAND":
            self.sp_type = "land"
            if position_ok:
                sp.position = np.array([hold[0], hold[1], math.nan])
            sp.velocity = np.array([math.nan, math.nan, p["MPC_LAND_SPEED"]])
            return sp, None
        if mode == "AUTO.RTL":
            return self._rtl_setpoint(est, landed, sp), None
        if mode == "OFFBOARD" and offboard_sp is not None:
            o = offboard_sp
            out = Setpoint(o.position.copy(), o.velocity.copy(), o.acceleration.copy(), o.yaw, o.yawspeed)
            if not math.isfinite(out.yaw) and not math.isfinite(out.yawspeed):
                out.yaw = hyaw
            elif math.isfinite(out.yawspeed) and not math.isfinite(out.yaw):
                self.hold_yaw = frames.wrap_pi(est.yaw)
            return out, None
        sp.position = hold.copy()
        return sp, None

    # --- take-off (navigator_main.cpp NAV_TAKEOFF, takeoff.cpp)
    def takeoff_plan(self, t: int, est: Estimate, alt_amsl: float, yaw: float, lat: float, lon: float) -> TakeoffTarget:
        """PX4 navigator takeoff (navigator_main.cpp NAV_TAKEOFF, takeoff.cpp
        ``set_takeoff_position``): param7 AMSL; at least MIS_TAKEOFF_ALT above the current
        altitude (1.14); never down; param4 yaw; param5/6 lat/lon of the target."""
        tko_alt = self.params["MIS_TAKEOFF_ALT"]
        cur_amsl = self.cfg.home_alt_m - float(est.position_ned[2])
        min_amsl = cur_amsl + tko_alt
        if math.isfinite(alt_amsl):
            if alt_amsl < min_amsl:
                if alt_amsl < min_amsl - 0.1:
                    self._emit(t, f"Using minimum takeoff altitude: {tko_alt:.2f} m", SEV_CRITICAL)
                alt_amsl = min_amsl
        else:
            alt_amsl = min_amsl
            self._emit(t, f"Using minimum takeoff altitude: {tko_alt:.2f} m", SEV_INFO)
        if alt_amsl < cur_amsl:  # only with MIS_TAKEOFF_ALT < 0; PX4 keeps the check
            alt_amsl = cur_amsl
            self._emit(t, "Already higher than takeoff altitude", SEV_CRITICAL)
        xy = None
        if math.isfinite(lat) and math.isfinite(lon) and abs(lat) <= 90 and abs(lon) <= 180:
            xy = geodetic_to_ne(lat, lon, self.cfg.home_lat_deg, self.cfg.home_lon_deg)
        return TakeoffTarget(alt_amsl, xy, frames.wrap_pi(yaw) if math.isfinite(yaw) else math.nan)

    def _takeoff_setpoint(self, t: int, est: Estimate, landed: bool, sp: Setpoint, hold: np.ndarray) -> Setpoint:
        self.sp_type = "takeoff"
        cm = self.commander
        tko = cm.takeoff_target
        if tko is None:  # AUTO.TAKEOFF entered by DO_SET_MODE: MIS_TAKEOFF_ALT above where it started
            tko = cm.takeoff_target = self.takeoff_plan(t, est, math.nan, math.nan, math.nan, math.nan)
        target_d = self.cfg.home_alt_m - tko.alt_amsl
        if tko.xy is not None:
            hold = np.array([tko.xy[0], tko.xy[1], hold[2]])
        if math.isfinite(tko.yaw):
            sp.yaw = tko.yaw
        sp.position = np.array([hold[0], hold[1], target_d])
        if abs(float(est.position_ned[2]) - target_d) < 0.2 and not landed:
            self._emit(t, "Takeoff complete", SEV_INFO)
            cm.set_mode_internal(t, "AUTO.LOITER", "takeoff complete")
            self.on_mode_change("AUTO.LOITER", est)
            self.hold_pos = np.array([hold[0], hold[1], target_d])
            self.hold_yaw = sp.yaw
        return sp

    # --- RTL (rtl.cpp)
    def rtl_return_alt_amsl(self, est: Estimate) -> float:
        """PX4's return altitude (navigator/rtl.cpp, ``calculate_return_alt_from_cone_half_angle``).

        Within NAV_ACC_RAD of home: home + 2 x distance.  Within RTL_MIN_DIST: the lower of
        RTL_RETURN_ALT and the cone (distance / tan(RTL_CONE_ANG), the angle constrained to
        [1, 89] deg), but at least home + 2 x NAV_ACC_RAD.  Further out: RTL_RETURN_ALT.
        Never below the current altitude.
        """
        p = self.params
        hn, he, hd = self.home_ned
        home_amsl = self.cfg.home_alt_m - hd
        cur_amsl = self.cfg.home_alt_m - float(est.position_ned[2])
        dist = math.hypot(float(est.position_ned[0]) - hn, float(est.position_ned[1]) - he)
        acc_rad = p["NAV_ACC_RAD"]
        ret = home_amsl + p["RTL_RETURN_ALT"]
        if dist <= acc_rad:
            ret = home_amsl + 2.0 * dist
        else:
            if dist <= p["RTL_MIN_DIST"]:
                cone = math.radians(min(max(p["RTL_CONE_ANG"], 1.0), 89.0))
                ret = min(home_amsl + dist / math.tan(cone), ret)
            ret = max(ret, home_amsl + 2.0 * acc_rad)
        return max(ret, cur_amsl)

    def _rtl_setpoint(self, est: Estimate, landed: bool, sp: Setpoint) -> Setpoint:
        hn, he, _hd = self.home_ned
        if self._rtl_phase == 0:
            if landed:
                # PX4 rtl.cpp on_activation: "For safety reasons don't go into RTL if landed."
                self._rtl_phase = 4
                self.hold_pos = est.position_ned.copy()
            else:
                ret_d = self.cfg.home_alt_m - self.rtl_return_alt_amsl(est)
                self.hold_pos = np.array([est.position_ned[0], est.position_ned[1], ret_d])
                self._rtl_phase = 1
        assert self.hold_pos is not None
        if self._rtl_phase == 1:  # climb (or stay) to the return altitude
            sp.position = self.hold_pos.copy()
            if abs(float(est.position_ned[2]) - float(self.hold_pos[2])) < 0.5:
                self.hold_pos = np.array([hn, he, float(self.hold_pos[2])])
                self._rtl_phase = 2
        elif self._rtl_phase == 2:  # fly home
            sp.position = self.hold_pos.copy()
            if float(np.linalg.norm(est.position_ned[0:2] - np.array([hn, he]))) < 1.0:
                self._rtl_phase = 3
        elif self._rtl_phase == 3:  # land
            self.sp_type = "land"
            sp.position = np.array([hn, he, math.nan])
            sp.velocity = np.array([math.nan, math.nan, self.params["MPC_LAND_SPEED"]])
        else:  # landed when RTL started: stay on the ground
            sp.position = self.hold_pos.copy()
        return sp

    # --- DO_REPOSITION (navigator_main.cpp)
    def reposition(self, est: Estimate, lat: float, lon: float, alt: float, yaw: float) -> bool:
        """Fly to lat/lon/alt AMSL (NaN: the current position / altitude) in AUTO.LOITER, yaw
        (NaN: keep); applied now in AUTO.LOITER, else when AUTO.LOITER starts.  False when
        the target is unusable."""
        n, e = float(est.position_ned[0]), float(est.position_ned[1])
        if math.isfinite(lat) and math.isfinite(lon) and abs(lat) <= 90 and abs(lon) <= 180:
            n, e = geodetic_to_ne(lat, lon, self.cfg.home_lat_deg, self.cfg.home_lon_deg)
        d = self.cfg.home_alt_m - alt if math.isfinite(alt) else float(est.position_ned[2])
        target = np.array([n, e, d])
        if not np.all(np.abs(target) < 1e5):
            return False
        yaw = frames.wrap_pi(yaw) if math.isfinite(yaw) else math.nan
        if self.commander.mode == "AUTO.LOITER":
            self.on_mode_change("AUTO.LOITER", est)
            self.hold_pos = target
            if math.isfinite(yaw):
                self.hold_yaw = yaw
        else:
            self._reposition = (target, yaw)
        return True
