"""Avoidance commands: eqs. (4)-(6) and Algorithm 1 of the paper, with gaps 3-6 of docs/stack.md.

Conventions (one angle frame, the body frame, then NED for headings):

* Bearings: u < 0 is LEFT, u > 0 right; v < 0 up, v > 0 down (see avoidance.calibration).
* Steering δ_h ∈ [−1, 1]: **positive steers RIGHT** (clockwise seen from above, i.e. it
  increases the NED heading ψ). Near mass on the left (u < 0) gives δ_h > 0. Each
  superpixel contributes ``−sgn(u)·D·W_h`` (gap 3: eq. 4 has no sign). The paper's fusion
  δ_t = δ_hr − δ_hl of two unsigned per-image values becomes δ_t = δ_h,left + δ_h,right of
  signed ones, clipped to [−1, 1]; ``max_steer_deg`` turns it into an angle.
* Normalised signed mass (our choice): x = k·Σ(−sgn(u)·D·W_h)/S_n clipped to [−1, 1], with
  k = ``steer_mass_gain``. Σ D·W/S_n is the weighted FRACTION of the image that is near; a
  tree trunk 3 m ahead covers only ~10 % of one camera, so without a gain (k = 1) the
  steering is a few degrees and comes too late. Eq. (6) is then applied to x.
* Weights W = exp(−(u/(c·HFOV))²), exp(−(v/(c·VFOV))²) with c = ``weight_fov_scale``
  (1 = the paper). Over our ±80° rig the paper's W only falls to 0.4 at the edges, so a
  tree beside the path brakes almost as hard as one ahead; c < 1 focuses on the path.
* Vertical δ_v ∈ [−1, 1]: **positive climbs**; near mass below (v > 0) gives δ_v > 0.
* D (gap 4): ``D = e^(min(0, d_c − d))·N·S_n/(H·W)`` — the exponential is clamped at 1 so
  that a superpixel nearer than d_c counts fully but never more. Then φ ≤ S_n.
* p_coll (gap 4): δ_coll = (φ_h + φ_v)/(2·S_n) ∈ [0, 1] (the paper divides by S_n only,
  which reaches 2); ``p_coll = min(1, δ_coll·e^((δ_coll·G_c)²))`` — the paper's form,
  CLAMPED to 1. Non-decreasing in every D, so a nearer obstacle never lowers it.
* Algorithm 1 (gaps 5-6): the relative avoidance angle is made absolute (current NED yaw
  + δ_t), blended with the absolute goal heading on the circle
  (ψ_g + w_time·wrap(ψ_avoid − ψ_g)), and smoothed on the circle
  (ψ ← ψ + 0.3·wrap(target − ψ)); t_now is the capture time of the frame.
  t_c starts at the first frame's capture time.
* Blocked (our choice): while the smoothed p_coll ≥ ``blocked_p_coll`` the weight is 1 and
  t_c is now, as for a large avoidance angle. Otherwise a vehicle stopped (v_d ≈ 0) in front
  of a symmetric pocket of trees, where δ_t < ``small_angle_deg``, sits in the equilibrium
  ψ − ψ_g = w·δ/(1 − w) of the blend and never leaves.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from avoidance.config import AvoidConfig

F64 = NDArray[np.float64]


def wrap_pi(a: float) -> float:
    """Angle wrapped to [−π, π)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class SuperpixelSet:
    """Representative data of the superpixels of one image (eqs. 4-5 inputs)."""

    depth_m: F64  # representative (median) refined depth
    n_pixels: F64
    u_rad: F64
    v_rad: F64
    image_pixels: int  # H·W

    def mirrored(self) -> SuperpixelSet:
        return SuperpixelSet(self.depth_m, self.n_pixels, -self.u_rad, self.v_rad, self.image_pixels)


@dataclass(frozen=True)
class ImageCommand:
    delta_h: float
    delta_v: float
    p_coll: float
    phi_h: float
    phi_v: float
    n_superpixels: int


def _shape(x: float, g_a: float) -> float:
    """Eq. (6) on a normalised, signed mass: odd, |result| ≤ |x| ≤ 1."""
    return float(x * math.exp(-((x / g_a) ** 2)))


def superpixel_set(
    labels: NDArray[np.int32],
    n_labels: int,
    depth_m: NDArray[np.floating],
    u_rad: NDArray[np.floating],
    v_rad: NDArray[np.floating],
    max_depth_m: float,
    drop_per_depth: NDArray[np.floating] | None = None,
    max_drop_m: float | None = None,
) -> SuperpixelSet:
    """Per-superpixel representative depth and mean bearings on the labels' grid.

    Representative depth = the superpixel's mean depth (NaN/invalid count as ``max_depth_m``);
    maps at another resolution are sampled onto the labels' grid.

    Ground (our choice, docs/stack.md "ground"): with ``drop_per_depth`` (metres below the
    camera per metre of z-depth, per pixel) and ``max_drop_m`` (camera height above the
    ground minus a margin), a superpixel whose mean point lies more than ``max_drop_m``
    below the camera is the ground, not an obstacle: its depth counts as ``max_depth_m``
    (D ≈ 0). It still counts in S_n, so the normalisation does not depend on the altitude.
    """
    from avoidance.superpixels import to_grid

    shape = (labels.shape[0], labels.shape[1])
    dg = to_grid(depth_m, shape)
    d = np.where(np.isfinite(dg) & (dg > 0), np.minimum(dg, max_depth_m), max_depth_m).astype(np.float64)
    lab = labels.ravel()
    cnt = np.bincount(lab, minlength=n_labels).astype(np.float64)
    sd = np.bincount(lab, weights=d.ravel(), minlength=n_labels)
    su = np.bincount(lab, weights=to_grid(u_rad, shape).ravel().astype(np.float64), minlength=n_labels)
    sv = np.bincount(lab, weights=to_grid(v_rad, shape).ravel().astype(np.float64), minlength=n_labels)
    has = cnt > 0
    c = cnt[has]
    depth = sd[has] / c
    if drop_per_depth is not None and max_drop_m is not None and math.isfinite(max_drop_m):
        k = to_grid(drop_per_depth, shape).ravel().astype(np.float64)
        drop = np.bincount(lab, weights=d.ravel() * k, minlength=n_labels)[has] / c
        depth = np.where(drop > max_drop_m, max_depth_m, depth)
    return SuperpixelSet(depth, c, su[has] / c, sv[has] / c, int(labels.size))


def mass_and_weight(sp: SuperpixelSet, cfg: AvoidConfig, hfov_rad: float) -> tuple[F64, F64]:
    """Eq. (5)'s per-superpixel mass D = e^min(0, d_c − d)·N·S_n/(H·W) and eq. (4)'s
    horizontal weight W_h = e^−(u/(c·hfov))²; their product is what each superpixel weighs
    in the steering and in φ_h."""
    s_n = int(sp.depth_m.size)
    d = np.where(np.isfinite(sp.depth_m), sp.depth_m, cfg.max_depth_m)
    area = sp.n_pixels * s_n / float(sp.image_pixels)
    big_d = np.exp(np.minimum(0.0, cfg.d_c_m - d)) * area
    c = cfg.weight_fov_scale
    w_h = np.exp(-((sp.u_rad / (c * hfov_rad)) ** 2))
    return big_d, w_h


def image_command(sp: SuperpixelSet, cfg: AvoidConfig, hfov_rad: float, vfov_rad: float) -> ImageCommand:
    """Eqs. (4)-(6) and get-steering-and-collision-prob for one image."""
    s_n = int(sp.depth_m.size)
    if s_n == 0 or sp.image_pixels <= 0:
        return ImageCommand(0.0, 0.0, 0.0, 0.0, 0.0, 0)
    big_d, w_h = mass_and_weight(sp, cfg, hfov_rad)
    c = cfg.weight_fov_scale
    w_v = np.exp(-((sp.v_rad / (c * vfov_rad)) ** 2))
    phi_h = float(np.sum(big_d * w_h))
    phi_v = float(np.sum(big_d * w_v))
    k = cfg.steer_mass_gain
    x_h = float(np.clip(-k * np.sum(np.sign(sp.u_rad) * big_d * w_h) / s_n, -1.0, 1.0))
    x_v = float(np.clip(k * np.sum(np.sign(sp.v_rad) * big_d * w_v) / s_n, -1.0, 1.0))
    delta_coll = min(1.0, max(0.0, (phi_h + phi_v) / (2.0 * s_n)))
    p_coll = min(1.0, delta_coll * math.exp((delta_coll * cfg.g_c) ** 2))
    return ImageCommand(_shape(x_h, cfg.g_a), _shape(x_v, cfg.g_a), p_coll, phi_h, phi_v, s_n)


def fuse(cmds: dict[int, ImageCommand]) -> tuple[float, float, float]:
    """Left/right fusion: (δ_t steering, δ_v, p_coll of this frame). Empty -> zeros."""
    if not cmds:
        return 0.0, 0.0, 0.0
    vals = list(cmds.values())
    delta_t = float(np.clip(sum(c.delta_h for c in vals), -1.0, 1.0))
    delta_v = float(np.mean([c.delta_v for c in vals]))
    p = float(np.mean([c.p_coll for c in vals]))
    return delta_t, delta_v, min(1.0, max(0.0, p))


@dataclass(frozen=True)
class Setpoint:
    """What the offboard client sends: NED velocity + NED yaw, plus the values for telemetry."""

    vn_mps: float
    ve_mps: float
    vd_mps: float
    yaw_rad: float
    v_d_mps: float
    p_coll: float
    at_goal: bool


@dataclass
class HeadingController:
    """command-for-desired-location (Algorithm 1) with the smoothing on the circle."""

    cfg: AvoidConfig
    psi_prev: float | None = None
    p_prev: float | None = None
    t_c_ns: int | None = None
    last_target: float = field(default=0.0)

    def get_weight(self, delta_deg: float, t_ns: int) -> float:
        if abs(delta_deg) < self.cfg.small_angle_deg:
            return 0.5
        self.t_c_ns = t_ns
        return min(abs(delta_deg) / self.cfg.full_weight_deg, 1.0)

    def step(
        self,
        delta_t: float,
        delta_v: float,
        p_coll_frame: float,
        position_ned_m: tuple[float, float, float],
        yaw_rad: float,
        goal_ne_m: tuple[float, float],
        t_ns: int,
    ) -> Setpoint:
        cfg = self.cfg
        p_frame = min(1.0, max(0.0, p_coll_frame)) if math.isfinite(p_coll_frame) else 1.0
        p = p_frame if self.p_prev is None else cfg.p_coll_keep * self.p_prev + (1 - cfg.p_coll_keep) * p_frame
        p = min(1.0, max(0.0, p))
        self.p_prev = p
        if self.psi_prev is None:
            self.psi_prev = wrap_pi(yaw_rad)
        if self.t_c_ns is None:
            self.t_c_ns = t_ns
        n, e, dn = position_ned_m
        dist = math.hypot(goal_ne_m[0] - n, goal_ne_m[1] - e)
        alt_err = cfg.altitude_m - (-dn)
        if dist > cfg.goal_threshold_m:
            v_d = cfg.v_max_mps * (1.0 - p)
            if cfg.arrival_gain_per_s > 0:
                # arrival (our addition, docs/stack.md): the heading is smoothed, so at full speed
                # the vehicle can circle a goal it never quite points at; braking near it cannot.
                v_d = min(v_d, cfg.arrival_gain_per_s * dist)
            psi_g = math.atan2(goal_ne_m[1] - e, goal_ne_m[0] - n)
            delta_rad = math.radians(cfg.max_steer_deg) * delta_t
            w = self.get_weight(math.degrees(delta_rad), t_ns)
            if p >= cfg.blocked_p_coll:
                # blocked (our choice, docs/stack.md): the avoidance holds the heading on its
                # own, as get-weight does for a large angle, so the goal cannot pull the
                # stopped vehicle back into the obstacle (a stuck equilibrium otherwise)
                w, self.t_c_ns = 1.0, t_ns
            w_time = math.exp(-cfg.w_time_decay_per_s * max(0.0, (t_ns - self.t_c_ns) * 1e-9)) * w
            psi_avoid = wrap_pi(yaw_rad + delta_rad)
            target = wrap_pi(psi_g + w_time * wrap_pi(psi_avoid - psi_g))
            self.last_target = target
            psi = wrap_pi(self.psi_prev + (1.0 - cfg.heading_keep) * wrap_pi(target - self.psi_prev))
            at_goal = False
        else:
            v_d, psi, at_goal = 0.0, self.psi_prev, True
        self.psi_prev = psi
        vz_up = float(np.clip(cfg.altitude_gain * alt_err + delta_v * cfg.vz_max_mps, -cfg.vz_max_mps, cfg.vz_max_mps))
        course = psi
        if not at_goal and dist < cfg.arrival_radius_m:
            # terminal phase (our addition, docs/stack.md): Algorithm 1 flies along the smoothed
            # heading, which orbits a goal surrounded by trees; near it, fly at the goal itself
            course = math.atan2(goal_ne_m[1] - e, goal_ne_m[0] - n)
        return Setpoint(v_d * math.cos(course), v_d * math.sin(course), -vz_up, psi, v_d, p, at_goal)
