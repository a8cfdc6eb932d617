"""State estimation: attitude filter + a filterpy Kalman filter for position/velocity.

The translational filter (``filterpy.kalman.KalmanFilter``) has the state
``[p_N, p_E, p_D, v_N, v_E, v_D, baro_offset, b_N, b_E, b_D]`` in the local NED frame
(``b``: accelerometer bias, plus what the attitude error makes of gravity, expressed in NED
and modelled as a random walk, as PX4's EKF2 estimates its delta-velocity bias).  It is
predicted with every IMU sample (the accelerometer's specific force rotated to NED by
the attitude estimate, plus gravity, is the control input) and updated with the position
sensor (position + velocity) and the barometer (``baro_alt = -p_D + baro_offset``).
Given the attitude, the model is linear, so the EKF's Jacobians are the constant model
matrices; the attitude itself (the non-linear part) is estimated by a Mahony
complementary filter, like PX4's ``attitude_estimator_q`` (gyro integration, tilt
correction from the accelerometer, heading correction from a heading sensor).

The vehicle simulates no magnetometer, so the emulator provides a heading sensor: the
true heading plus seeded Gaussian noise at 10 Hz (see ``Autopilot``).  This is the one
place ground truth enters, and it does so as a noisy sensor, the way a magnetometer
would; everything else the controllers see comes from this estimator.

Local NED origin: the world (ENU) origin of the simulation, i.e. local NED =
``vehicle.frames.enu_to_ned(world ENU)``; the configured home lat/lon/alt is at that origin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from filterpy.kalman import KalmanFilter
from numpy.typing import NDArray

from vehicle.frames import wrap_pi

FloatArray = NDArray[np.float64]
GRAVITY = 9.80665


def cross3(a: FloatArray, b: FloatArray) -> FloatArray:
    """Cross product of two 3-vectors (numpy's np.cross is ~20x slower for one pair)."""
    a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
    b0, b1, b2 = float(b[0]), float(b[1]), float(b[2])
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def norm3(v: FloatArray) -> float:
    """Euclidean norm of a small vector (faster than np.linalg.norm for 2-3 elements)."""
    return math.hypot(*v.tolist())


def _skew(w: FloatArray) -> FloatArray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _orthonormalize(r: FloatArray) -> FloatArray:
    u, _s, vt = np.linalg.svd(r)
    out: FloatArray = u @ vt
    return out


def rotation_from_euler(roll: float, pitch: float, yaw: float) -> FloatArray:
    cr, sr, cp, sp, cy, sy = (
        math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw), math.sin(yaw)
    )
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


@dataclass
class Estimate:
    """What the controllers and telemetry see (NED / FRD, SI units)."""

    position_ned: FloatArray = field(default_factory=lambda: np.zeros(3))
    velocity_ned: FloatArray = field(default_factory=lambda: np.zeros(3))
    R: FloatArray = field(default_factory=lambda: np.eye(3))  # body FRD -> NED
    rates_frd: FloatArray = field(default_factory=lambda: np.zeros(3))  # bias-corrected gyro
    accel_ned: FloatArray = field(default_factory=lambda: np.zeros(3))  # kinematic acceleration
    baro_alt_m: float = 0.0

    @property
    def yaw(self) -> float:
        return math.atan2(self.R[1, 0], self.R[0, 0])

    @property
    def roll(self) -> float:
        return math.atan2(self.R[2, 1], self.R[2, 2])

    @property
    def pitch(self) -> float:
        return math.asin(max(-1.0, min(1.0, -self.R[2, 0])))


class AttitudeFilter:
    """Mahony complementary filter on SO(3) (body FRD -> NED)."""

    def __init__(self, kp_acc: float = 0.2, ki: float = 0.02, kp_heading: float = 0.5) -> None:
        self.R = np.eye(3)
        self.bias = np.zeros(3)
        self.kp_acc = kp_acc
        self.ki = ki
        self.kp_heading = kp_heading
        self.initialised = False
        self.heading_seen = False
        self.run_time_s = 0.0
        self._yaw_err = 0.0
        self._n = 0

    def init_from_accel(self, accel_frd: FloatArray, yaw: float) -> None:
        ax, ay, az = (float(v) for v in accel_frd)
        # At rest the accelerometer reads -g along NED down: f_body = R^T (0, 0, -g).
        roll = math.atan2(-ay, -az)
        pitch = math.atan2(ax, math.sqrt(ay * ay + az * az))
        self.R = rotation_from_euler(roll, pitch, yaw)
        self.initialised = True

    def heading(self, yaw_meas: float) -> None:
        yaw = math.atan2(self.R[1, 0], self.R[0, 0])
        self._yaw_err = wrap_pi(yaw_meas - yaw)
        self.heading_seen = True

    def update(self, gyro_frd: FloatArray, accel_frd: FloatArray, dt: float) -> FloatArray:
        """Propagate with one IMU sample; returns the bias-corrected rates."""
        corr = np.zeros(3)
        an = float(norm3(accel_frd))
        # Tilt correction only when the specific force is close to 1 g (little acceleration).
        if 0.8 * GRAVITY < an < 1.2 * GRAVITY:
            v_hat = -self.R[2, :]  # R^T (0, 0, -1)
            corr += self.kp_acc * cross3(accel_frd / an, v_hat)
        if self._yaw_err != 0.0:
            corr += self.R[2, :] * (self.kp_heading * self._yaw_err)  # R^T (0, 0, k e)
            self._yaw_err *= max(0.0, 1.0 - self.kp_heading * dt)
        self.bias = np.clip(self.bias - self.ki * corr * dt, -0.05, 0.05)
        rates = gyro_frd - self.bias
        w = (rates + corr) * dt
        th = float(norm3(w))
        if th > 1e-12:
            k = _skew(w / th)
            dr = np.eye(3) + math.sin(th) * k + (1.0 - math.cos(th)) * (k @ k)
            self.R = self.R @ dr
        self.run_time_s += dt
        self._n += 1
        if self._n % 100 == 0:
            self.R = _orthonormalize(self.R)
        return rates


class Estimator:
    """Attitude filter + translational Kalman filter; health flags for the preflight checks."""

    POS_VAR_OK = 0.5**2  # m^2: horizontal/vertical position variance for "converged"
    VEL_VAR_OK = 0.5**2  # (m/s)^2
    GPS_TIMEOUT_NS = 1_000_000_000
    BARO_TIMEOUT_NS = 1_000_000_000
    IMU_TIMEOUT_NS = 100_000_000

    def __init__(self, accel_noise: float = 0.5, baro_std_m: float = 0.5, bias_walk: float = 0.05) -> None:
        self.bias_walk = bias_walk
        self.att = AttitudeFilter()
        kf = KalmanFilter(dim_x=10, dim_z=3)
        kf.x = np.zeros((10, 1))
        kf.P = np.diag([100.0, 100.0, 100.0, 10.0, 10.0, 10.0, 100.0, 0.1, 0.1, 0.1])
        self.kf = kf
        self.accel_noise = accel_noise
        self.baro_std_m = baro_std_m
        self._dt_cache: dict[int, tuple[FloatArray, FloatArray, FloatArray]] = {}
        self.last_imu_ns: int | None = None
        self.last_gps_ns: int | None = None
        self.last_baro_ns: int | None = None
        self.gps_fixes = 0
        self.baro_init = False
        self.out = Estimate()
        self._H_pos = np.hstack([np.eye(6), np.zeros((6, 4))])
        self._H_baro = np.array([[0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]])
        self._pending_yaw: float | None = None

    # --- sensor inputs --------------------------------------------------------------
    def _model(self, dt_ns: int) -> tuple[FloatArray, FloatArray, FloatArray]:
        cached = self._dt_cache.get(dt_ns)
        if cached is not None:
            return cached
        dt = dt_ns * 1e-9
        F = np.eye(10)
        F[0:3, 3:6] = np.eye(3) * dt
        F[0:3, 7:10] = -np.eye(3) * 0.5 * dt * dt
        F[3:6, 7:10] = -np.eye(3) * dt
        B = np.zeros((10, 3))
        B[0:3, :] = np.eye(3) * 0.5 * dt * dt
        B[3:6, :] = np.eye(3) * dt
        q = self.accel_noise**2
        Q = np.zeros((10, 10))
        Q[0:6, 0:6] = (B[0:6, :] @ B[0:6, :].T) * q
        Q[6, 6] = (0.01**2) * dt  # slow baro offset drift
        Q[7:10, 7:10] = np.eye(3) * (self.bias_walk**2) * dt  # bias random walk (m/s^2 per sqrt s)
        self._dt_cache[dt_ns] = (F, B, Q)
        return F, B, Q

    def imu(self, t_ns: int, accel_frd: FloatArray, gyro_frd: FloatArray) -> None:
        if not (np.all(np.isfinite(accel_frd)) and np.all(np.isfinite(gyro_frd))):
            return
        if not self.att.initialised:
            self.att.init_from_accel(accel_frd, self._pending_yaw or 0.0)
            self.last_imu_ns = t_ns
            return
        assert self.last_imu_ns is not None
        dt_ns = t_ns - self.last_imu_ns
        self.last_imu_ns = t_ns
        if dt_ns <= 0 or dt_ns > 100_000_000:
            return
        rates = self.att.update(gyro_frd, accel_frd, dt_ns * 1e-9)
        R = self.att.R
        acc_ned = R @ accel_frd + np.array([0.0, 0.0, GRAVITY])
        F, B, Q = self._model(dt_ns)
        self.kf.predict(u=acc_ned.reshape(3, 1), B=B, F=F, Q=Q)
        o = self.out
        o.R = R
        o.rates_frd = rates
        x = self.kf.x
        o.accel_ned = acc_ned - x[7:10, 0]
        o.position_ned = x[0:3, 0].copy()
        o.velocity_ned = x[3:6, 0].copy()

    def heading(self, yaw_ned: float) -> None:
        if not math.isfinite(yaw_ned):
            return
        if not self.att.initialised:
            self._pending_yaw = yaw_ned
            return
        self.att.heading(yaw_ned)

    def position(self, t_ns: int, pos_ned: FloatArray, vel_ned: FloatArray, std_m: float) -> None:
        z = np.concatenate([pos_ned, vel_ned]).reshape(6, 1)
        if not (np.all(np.isfinite(z)) and math.isfinite(std_m)):
            return
        s = max(float(std_m), 0.01)
        R = np.diag([s * s] * 3 + [(0.5 * s) ** 2 + 0.01] * 3)
        self.kf.update(z, R=R, H=self._H_pos)
        self.last_gps_ns = t_ns
        self.gps_fixes += 1
        self._refresh()

    def baro(self, t_ns: int, alt_m: float) -> None:
        if not math.isfinite(alt_m):
            return
        if not self.baro_init:
            # Offset so that the first reading agrees with the current height estimate.
            self.kf.x[6, 0] = alt_m + self.kf.x[2, 0]
            self.kf.P[6, 6] = 1.0
            self.baro_init = True
        self.kf.update(np.array([[alt_m]]), R=np.array([[self.baro_std_m**2]]), H=self._H_baro)
        self.last_baro_ns = t_ns
        self.out.baro_alt_m = alt_m
        self._refresh()

    def _refresh(self) -> None:
        x = self.kf.x
        self.out.position_ned = x[0:3, 0].copy()
        self.out.velocity_ned = x[3:6, 0].copy()

    # --- health -------------------------------------------------------------------
    def gps_ok(self, now_ns: int) -> bool:
        return self.last_gps_ns is not None and now_ns - self.last_gps_ns <= self.GPS_TIMEOUT_NS

    def baro_ok(self, now_ns: int) -> bool:
        return self.last_baro_ns is not None and now_ns - self.last_baro_ns <= self.BARO_TIMEOUT_NS

    def imu_ok(self, now_ns: int) -> bool:
        return self.last_imu_ns is not None and now_ns - self.last_imu_ns <= self.IMU_TIMEOUT_NS

    def attitude_ok(self, now_ns: int) -> bool:
        return self.att.initialised and self.att.run_time_s >= 0.5 and self.imu_ok(now_ns)

    def local_position_valid(self, now_ns: int) -> bool:
        P = self.kf.P
        return (
            self.gps_fixes >= 5
            and self.gps_ok(now_ns)
            and P[0, 0] < self.POS_VAR_OK
            and P[1, 1] < self.POS_VAR_OK
            and math.isfinite(float(self.kf.x.sum()))
        )

    def velocity_variance_ok(self) -> bool:
        P = self.kf.P
        return bool(P[3, 3] < self.VEL_VAR_OK and P[4, 4] < self.VEL_VAR_OK)

    def velocity_valid(self, now_ns: int) -> bool:
        return self.local_position_valid(now_ns) and self.velocity_variance_ok()

    def altitude_valid(self, now_ns: int) -> bool:
        return (self.baro_ok(now_ns) or self.gps_ok(now_ns)) and self.kf.P[2, 2] < self.POS_VAR_OK

    def converged(self, now_ns: int) -> bool:
        return (
            self.attitude_ok(now_ns)
            and self.local_position_valid(now_ns)
            and self.velocity_valid(now_ns)
            and self.altitude_valid(now_ns)
        )

    def variances(self) -> FloatArray:
        return np.diag(self.kf.P).copy()
