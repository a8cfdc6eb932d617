"""PX4-like multicopter control cascade (NED / FRD), one module per PX4 module in spirit.

position (mc_pos_control: P) -> velocity (PID) -> acceleration -> thrust vector + yaw
-> attitude (mc_att_control: P on the rotation error) -> body rates (mc_rate_control:
PID) -> normalised torques -> mixer (control allocation) -> motor commands.

Normalised torque: PX4 normalises torque by the airframe's largest achievable torque
(through the control allocator's effectiveness matrix).  Here a normalised torque of 1
means an angular acceleration of ``ALPHA_REF_RADPS2`` about roll/pitch (``ALPHA_REF_YAW``
about yaw), i.e. torque = inertia x that.  For a typical 1.5 kg quad the two agree within
a factor of about two, and this way PX4's default gains give the same closed-loop
bandwidth on any airframe the vehicle package defines (a deliberate difference, noted in
docs/autopilot.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from hil.autopilot.estimator import GRAVITY, Estimate, cross3, norm3
from hil.autopilot.params import Params

FloatArray = NDArray[np.float64]
NAN3 = (math.nan, math.nan, math.nan)
ALPHA_REF_RADPS2 = 100.0
ALPHA_REF_YAW_RADPS2 = 30.0
RATE_INT_LIM = 0.3  # PX4 MC_RR_INT_LIM / MC_PR_INT_LIM default
D_LPF_HZ = 30.0  # PX4 IMU_DGYRO_CUTOFF default


@dataclass
class Setpoint:
    """A trajectory setpoint like PX4's ``trajectory_setpoint``: NaN = not controlled."""

    position: FloatArray = field(default_factory=lambda: np.array(NAN3))
    velocity: FloatArray = field(default_factory=lambda: np.array(NAN3))
    acceleration: FloatArray = field(default_factory=lambda: np.array(NAN3))
    yaw: float = math.nan
    yawspeed: float = math.nan


@dataclass
class AttitudeSetpoint:
    R: FloatArray  # desired body FRD -> NED
    thrust: float  # normalised collective thrust per motor [0, 1]
    yawspeed_ff: float = 0.0


def _finite(v: FloatArray) -> NDArray[np.bool_]:
    return np.isfinite(v)


def _clamp_norm(v: FloatArray, limit: float) -> FloatArray:
    n = float(norm3(v))
    return v * (limit / n) if n > limit and n > 0 else v


class PositionController:
    """PX4 PositionControl: P on position, PID on velocity, thrust vector with a tilt limit."""

    def __init__(self, hover_thrust: float) -> None:
        self.hover_thrust = hover_thrust
        self.vel_int = np.zeros(3)
        self.vel_sp = np.zeros(3)
        self.acc_sp = np.zeros(3)
        self.pos_sp = np.array(NAN3)

    def reset(self) -> None:
        self.vel_int = np.zeros(3)

    def update(
        self, est: Estimate, sp: Setpoint, p: Params, dt: float, yaw_hold: float, max_up: float | None = None
    ) -> AttitudeSetpoint:
        pos = est.position_ned
        vel = est.velocity_ned
        kp = np.array([p["MPC_XY_P"], p["MPC_XY_P"], p["MPC_Z_P"]])
        vel_sp = np.where(_finite(sp.velocity), sp.velocity, 0.0)
        has_pos = _finite(sp.position)
        vel_sp = vel_sp + np.where(has_pos, kp * (np.where(has_pos, sp.position, 0.0) - pos), 0.0)
        controlled_vel = has_pos | _finite(sp.velocity)
        # Velocity limits (MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP / _DN).
        vel_sp[0:2] = _clamp_norm(vel_sp[0:2], p["MPC_XY_VEL_MAX"])
        up = p["MPC_Z_VEL_MAX_UP"] if max_up is None else min(max_up, p["MPC_Z_VEL_MAX_UP"])
        vel_sp[2] = min(max(vel_sp[2], -up), p["MPC_Z_VEL_MAX_DN"])
        self.vel_sp = np.where(controlled_vel, vel_sp, math.nan)
        self.pos_sp = sp.position.copy()

        kpv = np.array([p["MPC_XY_VEL_P_ACC"], p["MPC_XY_VEL_P_ACC"], p["MPC_Z_VEL_P_ACC"]])
        kiv = np.array([p["MPC_XY_VEL_I_ACC"], p["MPC_XY_VEL_I_ACC"], p["MPC_Z_VEL_I_ACC"]])
        kdv = np.array([p["MPC_XY_VEL_D_ACC"], p["MPC_XY_VEL_D_ACC"], p["MPC_Z_VEL_D_ACC"]])
        vel_err = np.where(controlled_vel, vel_sp - vel, 0.0)
        acc_ff = np.where(_finite(sp.acceleration), sp.acceleration, 0.0)
        acc_sp = kpv * vel_err + self.vel_int - np.where(controlled_vel, kdv * est.accel_ned, 0.0) + acc_ff
        # Horizontal acceleration limit so that the tilt limit is respected.
        tilt = math.radians(p["MPC_TILTMAX_AIR"])
        acc_sp[0:2] = _clamp_norm(acc_sp[0:2], GRAVITY * math.tan(tilt))
        # Specific thrust vector (NED): a = t + g e3  ->  t = a - g e3.
        t = acc_sp - np.array([0.0, 0.0, GRAVITY])
        t[2] = min(t[2], -0.1 * GRAVITY)  # always some upward thrust
        # Tilt limit on the thrust direction.
        horiz = float(norm3(t[0:2]))
        max_h = -t[2] * math.tan(tilt)
        sat_xy = horiz > max_h
        if sat_xy:
            t[0:2] *= max_h / horiz
        # Collective thrust normalised like PX4 (hover_thrust <=> 1 g).
        thrust = float(norm3(t)) / GRAVITY * self.hover_thrust
        thr_min, thr_max = p["MPC_THR_MIN"], p["MPC_THR_MAX"]
        sat_z = thrust >= thr_max or thrust <= thr_min
        thrust = min(max(thrust, thr_min), thr_max)
        # Integrator with anti-windup (PX4 stops integrating along saturated axes).
        int_gain = kiv * vel_err * dt
        if sat_xy:
            int_gain[0:2] = 0.0
        if sat_z:
            int_gain[2] = 0.0
        self.vel_int = self.vel_int + int_gain
        self.vel_int[0:2] = _clamp_norm(self.vel_int[0:2], GRAVITY * math.tan(tilt))
        self.vel_int[2] = min(max(self.vel_int[2], -GRAVITY), GRAVITY)
        self.acc_sp = acc_sp
        yaw = sp.yaw if math.isfinite(sp.yaw) else yaw_hold
        return AttitudeSetpoint(
            R=thrust_to_attitude(t, yaw),
            thrust=thrust,
            yawspeed_ff=sp.yawspeed if math.isfinite(sp.yawspeed) else 0.0,
        )


def thrust_to_attitude(t_ned: FloatArray, yaw: float) -> FloatArray:
    """PX4 bodyzToAttitude: body z opposite the thrust vector, heading ``yaw``."""
    n = float(norm3(t_ned))
    body_z = -t_ned / n if n > 1e-9 else np.array([0.0, 0.0, 1.0])
    y_c = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
    body_x = cross3(y_c, body_z)
    if body_z[2] < 0.0:
        body_x = -body_x
    nx = float(norm3(body_x))
    body_x = body_x / nx if nx > 1e-9 else np.array([1.0, 0.0, 0.0])
    body_y = cross3(body_z, body_x)
    return np.column_stack([body_x, body_y, body_z])


class AttitudeController:
    """mc_att_control: proportional control of the rotation error, rate limits."""

    def update(self, R: FloatArray, sp: AttitudeSetpoint, p: Params, yawrate_limit_dps: float) -> FloatArray:
        Re = sp.R.T @ R
        e = 0.5 * np.array([Re[2, 1] - Re[1, 2], Re[0, 2] - Re[2, 0], Re[1, 0] - Re[0, 1]])
        rates = -np.array([p["MC_ROLL_P"], p["MC_PITCH_P"], p["MC_YAW_P"]]) * e
        # Yaw-rate feed-forward expressed in body axes (PX4 adds it about the body z).
        rates[2] += sp.yawspeed_ff
        lim = np.radians(
            [p["MC_ROLLRATE_MAX"], p["MC_PITCHRATE_MAX"], min(p["MC_YAWRATE_MAX"], yawrate_limit_dps)]
        )
        out: FloatArray = np.clip(rates, -lim, lim)
        return out


class RateController:
    """mc_rate_control: PID on body rates -> normalised torque (see module docstring)."""

    def __init__(self) -> None:
        self.integral = np.zeros(3)
        self._prev_rates: FloatArray | None = None
        self._dterm = np.zeros(3)

    def reset(self) -> None:
        self.integral = np.zeros(3)

    def update(self, rates: FloatArray, rates_sp: FloatArray, p: Params, dt: float, landed: bool) -> FloatArray:
        kp = np.array([p["MC_ROLLRATE_P"], p["MC_PITCHRATE_P"], p["MC_YAWRATE_P"]])
        ki = np.array([p["MC_ROLLRATE_I"], p["MC_PITCHRATE_I"], p["MC_YAWRATE_I"]])
        kd = np.array([p["MC_ROLLRATE_D"], p["MC_PITCHRATE_D"], p["MC_YAWRATE_D"]])
        err = rates_sp - rates
        if self._prev_rates is not None and dt > 0:
            d = (rates - self._prev_rates) / dt
            a = dt / (dt + 1.0 / (2 * math.pi * D_LPF_HZ))
            self._dterm = self._dterm + a * (d - self._dterm)
        self._prev_rates = rates.copy()
        if not landed:
            self.integral = np.clip(self.integral + ki * err * dt, -RATE_INT_LIM, RATE_INT_LIM)
        out: FloatArray = kp * err + self.integral - kd * self._dterm
        return out


class Mixer:
    """Control allocation for the vehicle's rotors (pseudo-inverse of the effectiveness matrix).

    Works from ``sim.quad.params``: motor positions (FLU, converted to FRD), spin
    directions, maximum thrust per motor, torque/thrust ratio, inertia.  Saturation is
    handled like PX4 without airmode: yaw is given up first, then the collective is shifted.
    """

    def __init__(
        self,
        positions_frd: FloatArray,
        yaw_sign_frd: FloatArray,
        max_thrust_n: float,
        k_torque_m: float,
        inertia_frd: FloatArray,
    ) -> None:
        n = positions_frd.shape[0]
        self.n = n
        E = np.zeros((4, n))  # rows: roll, pitch, yaw torque (N m), total thrust (N), per unit command
        for i in range(n):
            x, y = float(positions_frd[i, 0]), float(positions_frd[i, 1])
            E[0, i] = -y * max_thrust_n
            E[1, i] = x * max_thrust_n
            E[2, i] = yaw_sign_frd[i] * k_torque_m * max_thrust_n
            E[3, i] = max_thrust_n
        self.E = E
        self.pinv = np.linalg.pinv(E)
        self.inertia = np.asarray(inertia_frd, dtype=float)
        self.max_thrust_n = max_thrust_n

    def mix(self, torque_norm: FloatArray, thrust_norm: float) -> FloatArray:
        alpha = torque_norm * np.array([ALPHA_REF_RADPS2, ALPHA_REF_RADPS2, ALPHA_REF_YAW_RADPS2])
        torque = self.inertia @ alpha
        total = thrust_norm * self.max_thrust_n * self.n
        u_rp = self.pinv[:, 0:2] @ torque[0:2]
        u_y = self.pinv[:, 2] * torque[2]
        u_t = self.pinv[:, 3] * total
        u = u_t + u_rp + u_y
        if float(u.max()) > 1.0 or float(u.min()) < 0.0:
            # give up yaw first
            base = u_t + u_rp
            k = 1.0
            for i in range(self.n):
                if u_y[i] > 0 and base[i] + u_y[i] > 1.0:
                    k = min(k, max(0.0, (1.0 - base[i]) / u_y[i]))
                elif u_y[i] < 0 and base[i] + u_y[i] < 0.0:
                    k = min(k, max(0.0, -base[i] / u_y[i]))
            u = base + k * u_y
            hi, lo = float(u.max()), float(u.min())
            if hi > 1.0 and lo > 0.0:
                u = u - min(hi - 1.0, lo)
            elif lo < 0.0 and hi < 1.0:
                u = u + min(-lo, 1.0 - hi)
        out: FloatArray = np.clip(u, 0.0, 1.0)
        return out


class LandDetector:
    """PX4 MulticopterLandDetector, simplified: low thrust + low speed for LNDMC_TRIG_TIME."""

    def __init__(self) -> None:
        self.landed = True
        self._since_ns: int | None = None

    def update(self, t_ns: int, armed: bool, thrust: float, hover_thrust: float, est: Estimate, p: Params, spooled_up: bool) -> bool:
        if not armed:
            self.landed = True
            self._since_ns = None
            return True
        if self.landed:
            # Take-off detected as soon as the controller commands more than the idle thrust
            # and the vehicle climbs (PX4: thrust above hover and not maybe_landed).
            if spooled_up and (est.velocity_ned[2] < -0.3 or thrust > 0.9 * hover_thrust and est.velocity_ned[2] < -0.1):
                self.landed = False
                self._since_ns = None
            return self.landed
        low_thrust = thrust <= p["MPC_THR_MIN"] + (hover_thrust - p["MPC_THR_MIN"]) * 0.3
        slow = abs(float(est.velocity_ned[2])) < p["LNDMC_Z_VEL_MAX"] and float(
            np.linalg.norm(est.velocity_ned[0:2])
        ) < p["LNDMC_XY_VEL_MAX"]
        if low_thrust and slow:
            if self._since_ns is None:
                self._since_ns = t_ns
            elif t_ns - self._since_ns >= int(p["LNDMC_TRIG_TIME"] * 1e9):
                self.landed = True
                self._since_ns = None
        else:
            self._since_ns = None
        return self.landed
