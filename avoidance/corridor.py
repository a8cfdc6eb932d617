"""The corridor law: steering and speed from the free distance along candidate headings.

Our law (``avoid.law: corridor``), an alternative to the paper's eqs. (4)-(6) and
Algorithm 1 (``avoid.law: paper``). It uses the same refined depth (mono CNN + stereo
refinement in the overlap); it differs in how that depth becomes a command:

1. **Points, not image mass.** Every pixel's refined z-depth becomes a 3-D point in the body
   frame (FLU) through the calibration's rays. Points lower than ``ground_clearance_m`` above
   the ground (camera height from the position estimate) are the ground; points more than
   ``band_m`` above or below the flight height cannot be hit. Per image column the
   ``points_per_column`` nearest remaining points are kept (a thin trunk is a few columns
   wide and stays; averaging over a superpixel would erase it). Refined depth ≤ 0 means
   "nearer than the fit can say": on rays at or above the horizon it counts as
   ``min_depth_m``, never as far; on downward rays as the ground the ray meets (a negative
   offset pushes the ground under the vehicle below zero first).
2. **Memory for the blind sides.** Points seen in the last ``memory_s`` are kept in the
   world frame (NED) and used only where the cameras do not look now (outside the current
   field of view, or nearer than ``memory_near_m``); a remembered point inside the current
   view is forgotten (the view shows nothing there now): a trunk that left
   the view while the vehicle passes it still blocks a turn toward it. Inside the view, the
   current frame is authoritative, so a moving obstacle leaves no trail there.
3. **Free distance along a corridor.** For a heading θ (body frame, θ > 0 is right, the
   stack's u convention) the free distance is how far a disc of radius r can
   travel along θ before it touches the ``block_k``-th point: one stray point does not
   block, two do. Headings are candidates on a grid over the view, minus ``view_margin_deg``
   at each edge, plus the goal's own bearing when it lies in the view.
4. **Choice.** A heading is feasible when its free distance reaches
   ``min(required_free_m, distance to the goal)`` for the corridor of radius ``radius_m``
   (``min_radius_m``, a squeeze through a narrow gap, when no heading is feasible at
   ``radius_m``). A heading whose wider ``comfort_radius_m`` corridor is not free pays
   ``comfort_cost`` (radians of the cost below): a wide gap beats a tight one, but a short
   squeeze still beats a long detour. Among feasible headings the one with the
   least ``|ψ − ψ_goal| + switch_cost·|ψ − ψ_chosen before|`` wins (the second term damps
   switching between two gaps; it is taken against the previous choice, not the course:
   the course between two alternating choices leads into the trunk between the gaps). If none is feasible the freest wins; if even that is
   shorter than ``blocked_free_m`` the vehicle is **blocked**.
5. **Blocked recovery.** Stop (v = 0) and yaw by ``recover_turn_deg`` per step toward the
   side whose half of the view is freer, keeping that side until a feasible heading shows.
   Nearer than ``radius_m`` to a point, back off from it at ``retreat_mps`` meanwhile.
6. **Speed** along the commanded course: the speed from which the vehicle stops, after a
   reaction time ``reaction_s`` and a first-order velocity decay ``brake_tau_s``, within
   the free distance less
   ``stop_margin_m``; the same along the vehicle's present velocity and every direction
   between it and the course (the vehicle sweeps them while it turns); at most V_max and ``arrival_gain·distance``. Nearness brakes, whatever
   the obstacle's image area.
7. **Heading damping.** The commanded course moves toward the chosen heading by at most
   ``yaw_rate_max_dps`` of capture time; the speed is computed along the commanded course
   itself, not the chosen one, so the vehicle never flies a course it did not check.
   The yaw setpoint is the course (the cameras look where the vehicle flies).

``p_coll`` (telemetry, and the property tests): the danger straight ahead,
``clip((d_c − free(0) )/(d_c − stop_margin), 0, 1)``: non-decreasing as any obstacle comes
nearer along its bearing, 1 when the corridor ahead is blocked within ``stop_margin``.

Mirror symmetry: the scene and the goal mirrored (θ → −θ) give the mirrored command, except
on exact ties between two headings, which are broken by the previous course and then to
the right (as the rules of the air say); the property test skips exact ties.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from avoidance.config import AvoidConfig, CorridorConfig
from avoidance.evade import EvadeParams, evade
from avoidance.routemap import RouteMap

F64 = NDArray[np.float64]
log = logging.getLogger("avoidance")

VEHICLE_RADIUS_M = 0.35  # arm + prop of the harness' quad_x_1200g, the disc the collision rule uses


def wrap_pi(a: float) -> float:
    """Angle wrapped to [−π, π)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class CameraRays:
    """One camera's decimated unit-z rays in the body frame (FLU) and its optical centre."""

    rays_flu: F64  # (H', W', 3)
    origin_flu_m: F64  # (3,)
    stride: int


@dataclass(frozen=True)
class CorridorCommand:
    """What the law decided for one frame (angles NED, speeds m/s)."""

    course_rad: float  # commanded yaw setpoint (= the course, except while backing off)
    speed_mps: float
    p_coll: float
    chosen_rad: float  # the heading chosen this frame (before rate limiting)
    free_m: float  # free distance along the commanded course
    blocked: bool
    n_points: int
    motion_rad: float | None = None  # direction of the velocity when it differs from course_rad

    @property
    def velocity_course_rad(self) -> float:
        return self.course_rad if self.motion_rad is None else self.motion_rad


def level_rotation(roll_rad: float, pitch_rad: float) -> F64:
    """Rotation from the body frame (FLU) to the yaw-aligned level frame (FLU), from PX4's
    roll and pitch (FRD convention: pitch > 0 is nose up, roll > 0 is right wing down)."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    flip = np.diag([1.0, -1.0, -1.0])  # FLU <-> FRD
    return np.asarray(flip @ ry @ rx @ flip, dtype=np.float64)


def points_from_depth(
    depth_m: NDArray[np.floating],
    cam: CameraRays,
    altitude_m: float | None,
    cfg: CorridorConfig,
    level_from_body: F64 | None = None,
) -> F64:
    """Obstacle points (N, 2), (forward, right) in metres, of one image, in the level frame
    (``level_from_body`` from :func:`level_rotation`; None: the body is taken as level).
    Heights are judged level, so a vehicle pitched nose-down to accelerate does not see the
    ground ahead rise into the flight band."""
    z = np.asarray(depth_m, dtype=np.float64)[:: cam.stride, :: cam.stride]
    h, w = cam.rays_flu.shape[:2]
    z = z[:h, :w]
    z = np.where(np.isfinite(z), z, np.inf)
    rays, origin = cam.rays_flu, cam.origin_flu_m
    if level_from_body is not None:
        rays, origin = rays @ level_from_body.T, level_from_body @ origin
    # refined depth <= 0: the fit says "nearer than anything it measured". Near, not far, on
    # rays at or above the horizon; on a downward ray the nearest thing it can be is the
    # ground it meets (the smallest mono depths are the ground under the vehicle, and an
    # offset t < 0 pushes them below zero first): such a pixel is the ground
    nonpos = z <= 0.0
    if nonpos.any():
        down = rays[..., 2] < -1e-3
        if altitude_m is not None and math.isfinite(altitude_m):
            with np.errstate(divide="ignore"):
                ground_z = np.where(down, (altitude_m + origin[2]) / np.maximum(-rays[..., 2], 1e-9), np.inf)
        else:
            ground_z = np.full(z.shape, np.inf)
        z = np.where(nonpos, np.where(down, ground_z, cfg.min_depth_m), z)
    z = np.minimum(z, 1e6)
    p = z[..., None] * rays + origin
    up = p[..., 2]
    keep = (np.abs(up) <= cfg.band_m) & (z < cfg.max_range_m)
    if altitude_m is not None and math.isfinite(altitude_m):
        keep &= (altitude_m + up) > cfg.ground_clearance_m
    rng = np.where(keep, np.hypot(p[..., 0], p[..., 1]), np.inf)
    k = min(cfg.points_per_column, rng.shape[0])
    idx = np.argpartition(rng, k - 1, axis=0)[:k]  # (k, W') rows of the k nearest per column
    cols = np.broadcast_to(np.arange(rng.shape[1]), idx.shape)
    sel = np.isfinite(rng[idx, cols])
    fwd = p[..., 0][idx, cols][sel]
    right = -p[..., 1][idx, cols][sel]
    return np.stack([fwd, right], axis=1)


def free_distance(points_fr: F64, headings_rad: F64, radius_m: float, block_k: int, cap_m: float) -> F64:
    """Free travel (m) of a disc of ``radius_m`` along each heading before it touches the
    ``block_k``-th point; ``cap_m`` when fewer points are in the way.

    Points farther than ``cap_m + 2·radius_m`` are dropped first: a disc touches such a point
    only after travelling more than ``cap_m`` (it hits at ``along − sqrt(r² − lat²) > along − r``
    with ``along > sqrt(|p|² − r²) ≥ cap_m + r``), so they can only be among the ``block_k``
    nearest when the answer is ``cap_m`` anyway. The result is the same, bit for bit
    (tests/property/test_corridor_properties.py); the work is the near points' only."""
    th = np.asarray(headings_rad, dtype=np.float64).reshape(1, -1)
    if points_fr.size == 0:
        return np.full(th.shape[1], cap_m)
    k = min(block_k, points_fr.shape[0])
    reach = cap_m + 2.0 * radius_m
    near = points_fr[:, 0] * points_fr[:, 0] + points_fr[:, 1] * points_fr[:, 1] <= reach * reach * (1.0 + 1e-9)
    if not near.all():
        points_fr = points_fr[near]
        if points_fr.shape[0] < k:  # the k-th nearest is one of the dropped ones: farther than cap_m
            return np.full(th.shape[1], cap_m)
    x = points_fr[:, :1]
    y = points_fr[:, 1:2]
    c, s = np.cos(th), np.sin(th)
    along = x * c + y * s
    lat = -x * s + y * c
    hit = (along > 0.0) & (np.abs(lat) < radius_m)
    d = np.where(hit, along - np.sqrt(np.maximum(0.0, radius_m * radius_m - lat * lat)), np.inf)
    kth = np.partition(d, k - 1, axis=0)[k - 1]
    return np.clip(kth, 0.0, cap_m)


def free_distance_moving(
    points_fr: F64,
    velocities_fr: F64,
    headings_rad: F64,
    radius_m: float,
    speed_mps: float,
    horizon_s: float,
    block_k: int,
    cap_m: float,
) -> F64:
    """Free travel (m) along each heading at ``speed_mps`` before a disc of ``radius_m`` meets
    the ``block_k``-th moving point (each at its own velocity, body frame) within
    ``horizon_s``; ``cap_m`` when fewer meet it. A point that crosses the heading after the
    vehicle has passed, or before it arrives, does not block it."""
    th = np.asarray(headings_rad, dtype=np.float64).reshape(1, -1)
    if points_fr.size == 0:
        return np.full(th.shape[1], cap_m)
    px, py = points_fr[:, :1], points_fr[:, 1:2]
    wx = speed_mps * np.cos(th) - velocities_fr[:, :1]  # velocity of the vehicle relative to the point
    wy = speed_mps * np.sin(th) - velocities_fr[:, 1:2]
    ww = np.maximum(wx * wx + wy * wy, 1e-12)
    pw = px * wx + py * wy
    pp = px * px + py * py - radius_m * radius_m
    disc = pw * pw - ww * pp
    with np.errstate(invalid="ignore"):
        # inside the disc already and closing: now; else the first touch, if it closes at all
        t_hit = np.where(pw <= 0.0, np.inf,
                         np.where(pp <= 0.0, 0.0, np.where(disc >= 0.0, (pw - np.sqrt(np.maximum(disc, 0.0))) / ww, np.inf)))
    d = np.where(t_hit <= horizon_s, speed_mps * t_hit, np.inf)
    k = min(block_k, d.shape[0])
    kth = np.partition(d, k - 1, axis=0)[k - 1]
    return np.clip(kth, 0.0, cap_m)


@dataclass
class CorridorPlanner:
    """The corridor law's state: previous course, blocked side, point memory (NED)."""

    cfg: CorridorConfig
    avoid: AvoidConfig
    view_half_rad: float  # half the rig's total horizontal field of view
    course_prev: float | None = None
    chosen_prev: float | None = None  # the heading chosen last frame (before rate limiting)
    t_prev_ns: int | None = None
    blocked_side: int = 0  # +1 right, -1 left, 0 not blocked
    _mem_ne: F64 = field(default_factory=lambda: np.zeros((0, 2)))  # remembered points, NED (north, east)
    _mem_t: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))  # their capture ns
    _mem_stereo: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(0, dtype=bool))  # measured by stereo
    _cell_hist: list[tuple[int, NDArray[np.int64]]] = field(default_factory=list)  # (t, occupied cells) per frame
    _moving: tuple[F64, F64] | None = None  # this frame's moving points and their velocities (body frame)
    route: RouteMap | None = None  # the occupancy grid and route (route_cell_m > 0), made on the first step
    route_bearing_prev: float | None = None  # the last route bearing (NED; None: the goal's bearing was used)

    def _free(self, pts: F64, headings: F64, radius: float) -> F64:
        """Free distance along ``headings``: the static points', and the moving points' met
        at full and at half speed (the vehicle may be braking), whichever is least."""
        cfg = self.cfg
        free = free_distance(pts, headings, radius, cfg.block_k, cfg.lookahead_m)
        if self._moving is not None and len(self._moving[0]):
            for v in (self.avoid.v_max_mps, 0.5 * self.avoid.v_max_mps):
                free = np.minimum(free, free_distance_moving(
                    self._moving[0], self._moving[1], headings, radius, v, cfg.predict_s, cfg.block_k, cfg.lookahead_m))
        return free

    def safe_speed(self, free_m: float) -> float:
        """The speed from which the vehicle stops within ``free_m − stop_margin_m``: it reacts
        after ``reaction_s``, then its velocity decays with time constant ``brake_tau_s``
        (PX4's velocity loop is first order, MPC_XY_VEL_P_ACC ≈ 1/τ), so it travels
        v·(t_r + τ) = free − margin."""
        d = max(0.0, free_m - self.cfg.stop_margin_m)
        return d / (self.cfg.reaction_s + self.cfg.brake_tau_s)

    def candidates(self) -> F64:
        span = max(0.0, self.view_half_rad - math.radians(self.cfg.view_margin_deg))
        n = max(3, int(round(2 * math.degrees(span) / self.cfg.heading_step_deg)) + 1)
        return np.linspace(-span, span, n)

    def _remember(self, pts_fr: F64, position_ne: tuple[float, float], yaw: float, t_ns: int,
                  stereo: NDArray[np.bool_] | None = None) -> F64:
        """Return the remembered points the cameras cannot see now (body frame), then add this
        frame's points (``stereo``: which of them stereo measured). A remembered point inside
        the current view is forgotten for good: the view shows nothing there now, so it was
        noise or has moved (except the near ones that ``memory_edge_deg`` and
        ``memory_stereo_range_m`` keep)."""
        c, s = math.cos(yaw), math.sin(yaw)
        n0, e0 = position_ne
        horizon = t_ns - int(self.cfg.memory_s * 1e9)
        keep_t = (self._mem_t > horizon) & (self._mem_t < t_ns)
        if self.cfg.memory_keep_near_m > 0 and self._mem_t.size:
            # older than memory_s but still beside the vehicle: kept (for the blind sides; in view
            # the frame replaces it below as it replaces every remembered point)
            near = np.hypot(self._mem_ne[:, 0] - n0, self._mem_ne[:, 1] - e0) < self.cfg.memory_keep_near_m
            long_horizon = t_ns - int(self.cfg.memory_keep_near_s * 1e9)
            keep_t |= near & (self._mem_t > long_horizon) & (self._mem_t < t_ns)
        old, old_t, old_st = self._mem_ne[keep_t], self._mem_t[keep_t], self._mem_stereo[keep_t]
        dn, de = old[:, 0] - n0, old[:, 1] - e0
        fwd, right = dn * c + de * s, -dn * s + de * c
        bearing, rng = np.abs(np.arctan2(right, fwd)), np.hypot(fwd, right)
        in_view = (bearing < self.view_half_rad - math.radians(2.0)) & (rng > self.cfg.memory_near_m)
        if self.cfg.memory_edge_deg > 0:
            # near the view's sides the cameras see only through the network, which reads a
            # surface 0.6-1.1 m away 1.5-2x too far (a gap's edge, a post): there a near point
            # remembered from a better view stays until memory_s, whatever the frame says
            edge = (bearing >= self.view_half_rad - math.radians(self.cfg.memory_edge_deg)) & (
                rng < self.cfg.memory_edge_range_m)
            in_view &= ~edge
        if self.cfg.memory_sticky_m > 0:
            in_view &= ~self._sticky(old, rng, horizon)
        if self.cfg.memory_stereo_range_m > 0:
            # a surface stereo measured stays for memory_s when near: nearer than ~1 m a beam
            # under the cameras drops below the stereo cut and a post leaves the overlap, and
            # the network alone reads them far or as the ground
            in_view &= ~(old_st & (rng < self.cfg.memory_stereo_range_m))
        blind = ~in_view
        ne = np.stack([n0 + pts_fr[:, 0] * c - pts_fr[:, 1] * s, e0 + pts_fr[:, 0] * s + pts_fr[:, 1] * c], axis=1)
        self._mem_ne = np.concatenate([old[blind], ne])
        self._mem_t = np.concatenate([old_t[blind], np.full(len(ne), t_ns, dtype=np.int64)])
        if self.cfg.memory_sticky_m > 0:
            self._note_cells(ne, position_ne, t_ns)
        new_st = np.zeros(len(ne), dtype=bool) if stereo is None else np.asarray(stereo, dtype=bool)
        self._mem_stereo = np.concatenate([old_st[blind], new_st])
        return np.stack([fwd[blind], right[blind]], axis=1)

    def _cell_keys(self, ne: F64) -> NDArray[np.int64]:
        cells = np.floor(ne / self.cfg.memory_sticky_cell_m).astype(np.int64)
        return np.asarray((cells[:, 0] + (1 << 20)) * (1 << 21) + (cells[:, 1] + (1 << 20)), dtype=np.int64)

    def _sticky(self, old_ne: F64, rng: F64, horizon_ns: int) -> NDArray[np.bool_]:
        """The remembered points nearer than ``memory_sticky_m`` whose cell (NED, of
        ``memory_sticky_cell_m``) at least ``memory_sticky_frames`` earlier frames within
        ``memory_s`` had points in: a surface seen again and again where it stands, not a
        flicker."""
        cfg = self.cfg
        out = np.zeros(len(old_ne), dtype=bool)
        self._cell_hist = [(t, k) for t, k in self._cell_hist if t > horizon_ns]
        near = rng < cfg.memory_sticky_m
        if not near.any() or not self._cell_hist:
            return out
        key = self._cell_keys(old_ne[near])
        hits = np.zeros(len(key), dtype=np.int64)
        for _, keys in self._cell_hist:
            hits += np.isin(key, keys)
        out[np.flatnonzero(near)] = hits >= cfg.memory_sticky_frames
        return out

    def _note_cells(self, ne: F64, position_ne: tuple[float, float], t_ns: int) -> None:
        """This frame's occupied cells near the vehicle, for :meth:`_sticky`."""
        cfg = self.cfg
        d = np.hypot(ne[:, 0] - position_ne[0], ne[:, 1] - position_ne[1])
        zone = d < cfg.memory_sticky_m + 2.0 * cfg.memory_sticky_cell_m
        self._cell_hist.append((t_ns, np.unique(self._cell_keys(ne[zone]))))

    def step(
        self,
        points_fr: F64,
        position_ne_m: tuple[float, float],
        yaw_rad: float,
        goal_ne_m: tuple[float, float],
        t_ns: int,
        velocity_ne_mps: tuple[float, float] | None = None,
        moving_fr: tuple[F64, F64] | None = None,
        stereo_mask: NDArray[np.bool_] | None = None,
        walkers_fr: tuple[F64, F64] | None = None,
    ) -> CorridorCommand:
        """One frame's command. ``points_fr`` are this frame's obstacle points (remembered for
        later frames); ``moving_fr`` are those of them that move, with their velocities
        (body frame, forward/right), met where they will be (avoidance/tracks.py);
        ``stereo_mask`` marks the points stereo measured (None: none); ``walkers_fr`` are the
        tracked walkers' centres and velocities (body frame), kept clear of with
        ``evade_s`` > 0 (avoidance/evade.py)."""
        cfg = self.cfg
        pts = self._obstacles(points_fr, position_ne_m, yaw_rad, t_ns, stereo_mask)
        self._moving = moving_fr
        dn, de = goal_ne_m[0] - position_ne_m[0], goal_ne_m[1] - position_ne_m[1]
        dist = math.hypot(dn, de)
        need = min(cfg.required_free_m, max(dist, 0.5))
        psi_g = self._route(pts, points_fr, position_ne_m, yaw_rad, goal_ne_m, math.atan2(de, dn), need)
        if self.course_prev is None:
            self.course_prev = wrap_pi(yaw_rad)
        dt_s = self._advance_clock(t_ns)
        th_goal = wrap_pi(psi_g - yaw_rad)
        cand = self._headings(th_goal)
        psi = wrap_pi_array(yaw_rad + cand)
        radius, free, tight = self._corridors(pts, cand, need)
        blocked = not (free >= need).any() and float(np.max(free)) < cfg.blocked_free_m
        look = (not blocked and self.route_bearing_prev is not None and cfg.route_turn_deg > 0
                and abs(th_goal) > math.radians(cfg.route_turn_deg))
        if look:
            # the route leaves far to a side (a gap the vehicle is beside): stop and turn the nose
            # to it, so the cameras see the way before the law judges it
            self.blocked_side = 0
            chosen = wrap_pi(yaw_rad + math.copysign(min(abs(th_goal), math.radians(cfg.recover_turn_deg)), th_goal))
            blocked = True
        elif blocked:
            chosen = self._recover(cand, free, th_goal, yaw_rad)
        else:
            chosen = self._choose(cand, psi, psi_g, free, tight, need)
        self.chosen_prev = None if blocked else chosen
        course = chosen if blocked else self._rate_limited(chosen, dt_s)
        self.course_prev = course
        th_course = wrap_pi(course - yaw_rad)
        th_move = self._move_bearing(th_course, blocked)
        free_course = self._free_course(pts, th_move, radius)
        v = 0.0 if blocked else self._speed(pts, free_course, th_move, yaw_rad, velocity_ne_mps, dist)
        motion: float | None = None if th_move == th_course else wrap_pi(yaw_rad + th_move)
        if blocked:
            motion, v = self._retreat(pts, yaw_rad, v)
        elif cfg.repel_range_m > 0:
            motion, v = self._repel(pts, yaw_rad, course if motion is None else motion, v)
        ev = None
        if cfg.evade_s > 0 and walkers_fr is not None and len(walkers_fr[0]):
            ev = self._evade(pts, yaw_rad, course if motion is None else motion, v, velocity_ne_mps, walkers_fr)
        if ev is not None:
            motion, v = ev
        elif blocked or v < cfg.stop_brake_below_mps:
            motion, v = self._stop_brake(course if motion is None else motion, motion, v, velocity_ne_mps)
        return CorridorCommand(course, v, self._p_coll(pts), chosen, free_course, blocked, int(pts.shape[0]),
                               motion)

    def _evade(self, pts: F64, yaw_rad: float, motion: float, v: float, velocity_ne_mps: tuple[float, float] | None,
               walkers_fr: tuple[F64, F64]) -> tuple[float, float] | None:
        """``evade_s``: (direction NED, speed) of the velocity nearest the command (``motion``,
        ``v``) that keeps the walkers clear (avoidance/evade.py), or None when the command does."""
        cfg = self.cfg
        th = wrap_pi(motion - yaw_rad)
        u_cmd = np.array([v * math.cos(th), v * math.sin(th)])
        v0 = np.zeros(2)
        if velocity_ne_mps is not None:
            c, s = math.cos(yaw_rad), math.sin(yaw_rad)
            vn, ve = velocity_ne_mps
            v0 = np.array([vn * c + ve * s, -vn * s + ve * c])

        def max_speed(bearings: F64) -> F64:
            free = self._free(pts, bearings, cfg.min_radius_m)
            free = np.where(np.abs(bearings) > self.view_half_rad, np.minimum(free, cfg.evade_blind_free_m), free)
            return np.maximum(0.0, free - cfg.stop_margin_m) / (cfg.reaction_s + cfg.brake_tau_s)

        params = EvadeParams(horizon_s=cfg.evade_s, reaction_s=cfg.reaction_s, tau_s=cfg.brake_tau_s,
                             vehicle_radius_m=VEHICLE_RADIUS_M, walker_radius_m=cfg.evade_walker_radius_m,
                             margin_m=cfg.evade_margin_m, margin_growth_mps=cfg.evade_margin_growth_mps,
                             clear_gain=cfg.evade_clear_gain,
                             speed_error=cfg.evade_speed_error, heading_error_deg=cfg.evade_heading_error_deg,
                             v_max_mps=self.avoid.v_max_mps,
                             speeds=tuple(self.avoid.v_max_mps * f for f in (0.25, 0.5, 0.75, 1.0)))
        out = evade(u_cmd, v0, walkers_fr[0], walkers_fr[1], max_speed, params)
        if out is None:
            return None
        u, clear = out
        speed = float(math.hypot(u[0], u[1]))
        direction = wrap_pi(yaw_rad + math.atan2(u[1], u[0])) if speed > 1e-9 else motion
        if log.isEnabledFor(logging.DEBUG):
            log.debug("corridor evade: command (%.2f, %.2f) -> (%.2f, %.2f) body m/s, clearance %.2f m, %d walkers",
                      u_cmd[0], u_cmd[1], u[0], u[1], clear, len(walkers_fr[0]))
        return direction, speed

    def _route(self, pts: F64, points_fr: F64, position_ne_m: tuple[float, float], yaw_rad: float,
               goal_ne_m: tuple[float, float], psi_goal: float, need: float) -> float:
        """The bearing (NED) the law steers for: the goal's, or with ``route_cell_m`` > 0 the
        shortest path's on the grid of every point seen so far (avoidance/routemap.py); with
        ``route_goal_first`` only while the goal's own bearing is not feasible now (in view and
        ``need`` free in ``pts``, this frame's and the remembered points)."""
        cfg = self.cfg
        if cfg.route_cell_m <= 0:
            return psi_goal
        if self.route is None:
            self.route = RouteMap(cfg.route_cell_m, cfg.route_margin_m, cfg.route_hits, cfg.route_hit_cap,
                                  cfg.route_clear, cfg.route_radius_m, cfg.route_soft_m, cfg.route_soft_cost,
                                  cfg.route_lookahead_m, cfg.route_range_m)
        self.route.update(points_fr, position_ne_m, yaw_rad, goal_ne_m, self.view_half_rad)
        if cfg.route_goal_first:
            th = wrap_pi(psi_goal - yaw_rad)
            span = self.candidates()[-1]
            if abs(th) <= span and float(self._free(pts, np.array([th]), cfg.radius_m)[0]) >= need:
                self.route_bearing_prev = None
                return psi_goal
        b = self.route.bearing(position_ne_m)
        self.route_bearing_prev = b
        if b is not None and log.isEnabledFor(logging.DEBUG):
            log.debug("corridor route bearing %.1f deg (goal %.1f deg)", math.degrees(b), math.degrees(psi_goal))
        return psi_goal if b is None else b

    def _obstacles(self, points_fr: F64, position_ne_m: tuple[float, float], yaw_rad: float, t_ns: int,
                   stereo_mask: NDArray[np.bool_] | None = None) -> F64:
        """This frame's points and the remembered ones the cameras cannot see now (body frame);
        this frame's points are remembered for later frames."""
        remembered = self._remember(points_fr, position_ne_m, yaw_rad, t_ns, stereo_mask)
        if log.isEnabledFor(logging.DEBUG) and remembered.size:
            o = np.argsort(np.hypot(remembered[:, 0], remembered[:, 1]))[:3]
            log.debug("corridor remembered nearest (fwd, right) m: %s of %d", np.round(remembered[o], 2).tolist(),
                      len(remembered))
        return np.concatenate([points_fr, remembered]) if remembered.size else points_fr

    def _advance_clock(self, t_ns: int) -> float:
        """Seconds since the previous frame (0.1 on the first), and this frame's time kept."""
        dt_s = 0.1 if self.t_prev_ns is None else max(0.0, (t_ns - self.t_prev_ns) * 1e-9)
        self.t_prev_ns = t_ns
        return dt_s

    def _headings(self, th_goal: float) -> F64:
        """The candidate headings (body frame), plus the goal's bearing when it is in view."""
        cand = self.candidates()
        if abs(th_goal) <= cand[-1]:
            cand = np.append(cand, th_goal)
        return cand

    def _corridors(self, pts: F64, cand: F64, need: float) -> tuple[float, F64, F64]:
        """The corridor radius flown, the free distance along each candidate at that radius,
        and per candidate 1.0 where its comfortable (wider) corridor is not free, else 0.0.

        The normal corridor decides feasibility; the squeeze is the fallback; headings whose
        comfortable corridor is not free pay comfort_cost: a short squeeze beats a long
        detour, a wide gap beats a tight one."""
        cfg = self.cfg
        radius = cfg.radius_m
        free = self._free(pts, cand, radius)
        if not (free >= need).any() and cfg.min_radius_m < cfg.radius_m:
            radius = cfg.min_radius_m
            free = self._free(pts, cand, radius)
        tight = np.zeros_like(cand)
        if cfg.comfort_cost > 0 and cfg.comfort_radius_m > radius:
            tight = (self._free(pts, cand, cfg.comfort_radius_m) < need).astype(np.float64)
        return radius, free, tight

    def _choose(self, cand: F64, psi: F64, psi_g: float, free: F64, tight: F64, need: float) -> float:
        """The heading (NED) chosen when not blocked: the cheapest feasible one, else the freest."""
        cfg = self.cfg
        self.blocked_side = 0
        feasible = free >= need
        if not feasible.any():
            cost = -free + 1e-3 * np.abs(wrap_pi_array(psi - psi_g))
            return float(psi[int(np.argmin(cost))])
        # hysteresis against the previous CHOICE, not the rate-limited course: with two gaps
        # either side of a trunk, the course between them is equally far from both, and
        # alternating choices would fly it straight into the trunk
        ref = self.course_prev if self.chosen_prev is None else self.chosen_prev
        assert ref is not None  # step() sets course_prev first
        cost = (np.abs(wrap_pi_array(psi - psi_g)) + cfg.switch_cost * np.abs(wrap_pi_array(psi - ref))
                + cfg.comfort_cost * tight)
        cost = np.where(feasible, cost, np.inf)
        # exact ties: to the right (deterministic, documented)
        order = np.lexsort((-cand, cost))
        return float(psi[order[0]])

    def _recover(self, cand: F64, free: F64, th_goal: float, yaw_rad: float) -> float:
        """Blocked: the yaw (NED) a recovery turn toward the freer half of the view reaches;
        the side is picked once and kept until the vehicle is no longer blocked."""
        if self.blocked_side == 0:
            right = float(np.mean(free[cand > 0])) if (cand > 0).any() else 0.0
            left = float(np.mean(free[cand < 0])) if (cand < 0).any() else 0.0
            side_goal = 1 if th_goal >= 0 else -1
            self.blocked_side = side_goal if abs(right - left) < 1e-9 else (1 if right > left else -1)
        return wrap_pi(yaw_rad + self.blocked_side * math.radians(self.cfg.recover_turn_deg))

    def _rate_limited(self, chosen: float, dt_s: float) -> float:
        """The previous course moved toward ``chosen`` by at most the yaw rate over ``dt_s``."""
        assert self.course_prev is not None  # step() sets it first
        max_step = math.radians(self.cfg.yaw_rate_max_dps) * max(dt_s, 1e-3)
        return wrap_pi(self.course_prev + float(np.clip(wrap_pi(chosen - self.course_prev), -max_step, max_step)))

    def _move_bearing(self, th_course: float, blocked: bool) -> float:
        """The velocity's bearing from the nose (body frame): the course's, or, with
        ``motion_view_deg``, the course's clipped to that angle either side of the nose (not
        while blocked: backing off goes where it must)."""
        lim = math.radians(self.cfg.motion_view_deg)
        if blocked or lim <= 0.0 or abs(th_course) <= lim:
            return th_course
        return math.copysign(lim, th_course)

    def _free_course(self, pts: F64, th_course: float, radius: float) -> float:
        """The free distance along the commanded course (body frame); a course outside the
        view is not seen now, so it gets no more than a creep."""
        free_course = float(self._free(pts, np.array([th_course]), radius)[0])
        if abs(th_course) > self.view_half_rad:
            free_course = min(free_course, self.cfg.blocked_free_m)  # not seen now: creep only
        return free_course

    def _speed(
        self,
        pts: F64,
        free_course: float,
        th_course: float,
        yaw_rad: float,
        velocity_ne_mps: tuple[float, float] | None,
        dist: float,
    ) -> float:
        """The speed along the commanded course when not blocked: one it can stop from along
        the course and along every direction it sweeps from its present velocity to the
        course, at most V_max and arrival_gain·distance, scaled by :meth:`_turn_factor`."""
        cfg, av = self.cfg, self.avoid
        v = min(av.v_max_mps, self.safe_speed(free_course))
        if velocity_ne_mps is not None and math.hypot(*velocity_ne_mps) > 0.3:
            # the vehicle keeps flying its present velocity while it turns to the new
            # course: that direction must be free enough to brake in, too
            # while it turns, it sweeps every direction between the two: check them all
            th_vel = wrap_pi(math.atan2(velocity_ne_mps[1], velocity_ne_mps[0]) - yaw_rad)
            sweep = th_vel + np.linspace(0.0, 1.0, 7) * wrap_pi(th_course - th_vel)
            free_vel = float(np.min(self._free(pts, sweep, cfg.min_radius_m)))
            safe_vel = self.safe_speed(free_vel)
            v = min(v, safe_vel)
            speed = math.hypot(*velocity_ne_mps)
            if cfg.brake_from_actual and speed > safe_vel:
                # the vehicle is already faster than it can stop from in the free distance
                # (a far-read trunk seen late, or the speed overshoot of a turn): commanding
                # the safe speed would decelerate it by only P*(speed - safe); command as far
                # below the safe speed as it is above, down to 0, and it brakes twice as hard
                v = min(v, max(0.0, 2.0 * safe_vel - speed))
        if av.arrival_gain_per_s > 0:
            v = min(v, av.arrival_gain_per_s * dist)
        if cfg.moving_slow_mps > 0 and self._moving is not None and len(self._moving[0]):
            mp = self._moving[0]
            near = (np.hypot(mp[:, 0], mp[:, 1]) < cfg.moving_slow_range_m) & (mp[:, 0] > 0.0)
            if near.any():
                v = min(v, cfg.moving_slow_mps)
        return v * self._turn_factor(th_course, yaw_rad, velocity_ne_mps)

    def _turn_factor(self, th_course: float, yaw_rad: float, velocity_ne_mps: tuple[float, float] | None) -> float:
        """``turn_slow_deg``: 1 while the commanded velocity (``th_course``, body frame) and the
        actual one (above 0.3 m/s) point within that angle of the nose, falling linearly to 0 at
        ``turn_stop_deg``; 1 when the option is off."""
        cfg = self.cfg
        if cfg.turn_slow_deg <= 0:
            return 1.0
        off = abs(th_course)
        if velocity_ne_mps is not None and math.hypot(*velocity_ne_mps) > 0.3:
            off = max(off, abs(wrap_pi(math.atan2(velocity_ne_mps[1], velocity_ne_mps[0]) - yaw_rad)))
        lo, hi = math.radians(cfg.turn_slow_deg), math.radians(cfg.turn_stop_deg)
        return float(np.clip((hi - off) / (hi - lo), 0.0, 1.0))

    def _repel(self, pts: F64, yaw_rad: float, course: float, v: float) -> tuple[float | None, float]:
        """``repel_range_m``: the velocity (direction NED, speed) of the course at ``v`` plus a push
        away from the nearest surface, when its ``block_k`` nearest points are nearer than
        ``repel_range_m``: ``repel_mps`` at the vehicle's radius (0.35 m), linear to 0 at the range,
        along the mean of their directions. (None, ``v``) when nothing is that near."""
        cfg = self.cfg
        if pts.shape[0] < cfg.block_k:
            return None, v
        rng = np.hypot(pts[:, 0], pts[:, 1])
        d = float(np.partition(rng, cfg.block_k - 1)[cfg.block_k - 1])
        near = rng <= d  # the block_k nearest and any as near (a mirrored scene, a mirrored push)
        if d >= cfg.repel_range_m:
            return None, v
        body = VEHICLE_RADIUS_M  # arm + prop
        push = cfg.repel_mps * float(np.clip((cfg.repel_range_m - d) / max(cfg.repel_range_m - body, 1e-6), 0.0, 1.0))
        away = -pts[near] / np.maximum(rng[near], 1e-6)[:, None]  # body frame (fwd, right), unit
        u = away.mean(axis=0)
        n = float(np.hypot(u[0], u[1]))
        if n < 1e-6:
            return None, v
        ang = yaw_rad + math.atan2(u[1], u[0])  # NED
        vn = v * math.cos(course) + push * math.cos(ang)
        ve = v * math.sin(course) + push * math.sin(ang)
        return math.atan2(ve, vn), math.hypot(vn, ve)

    def _retreat(self, pts: F64, yaw_rad: float, v: float) -> tuple[float | None, float]:
        """Blocked: the direction (NED) and speed of backing off, or (None, ``v``) unchanged.

        Stopped nearer than radius_m to something, the vehicle would turn in place with its
        props beside a trunk; it moves straight away from the nearest point."""
        cfg = self.cfg
        if not (pts.size and cfg.retreat_mps > 0):
            return None, v
        rng = np.hypot(pts[:, 0], pts[:, 1])
        k = int(np.argmin(rng))
        if rng[k] < cfg.radius_m:
            return wrap_pi(yaw_rad + math.atan2(-pts[k, 1], -pts[k, 0])), cfg.retreat_mps
        return None, v

    def _stop_brake(self, direction: float, motion: float | None, v: float,
                    velocity_ne_mps: tuple[float, float] | None) -> tuple[float | None, float]:
        """``stop_brake_gain``: the law stops (the caller's test) and the vehicle moves faster than
        ``stop_brake_min_mps``: the velocity (direction NED, speed) of the stop, creep or retreat
        (``v`` along ``direction``) minus the gain times the vehicle's velocity, at most V_max;
        (``motion``, ``v``) unchanged otherwise."""
        cfg = self.cfg
        if cfg.stop_brake_gain <= 0 or velocity_ne_mps is None:
            return motion, v
        vn, ve = velocity_ne_mps
        if math.hypot(vn, ve) < cfg.stop_brake_min_mps:
            return motion, v
        cn = v * math.cos(direction) - cfg.stop_brake_gain * vn
        ce = v * math.sin(direction) - cfg.stop_brake_gain * ve
        return math.atan2(ce, cn), min(math.hypot(cn, ce), self.avoid.v_max_mps)

    def _p_coll(self, pts: F64) -> float:
        """The danger straight ahead: clip((d_c − free(0)) / (d_c − stop_margin), 0, 1)."""
        cfg, av = self.cfg, self.avoid
        ahead = float(free_distance(pts, np.array([0.0]), cfg.radius_m, cfg.block_k, cfg.lookahead_m)[0])
        span = max(1e-6, av.d_c_m - cfg.stop_margin_m)
        return float(np.clip((av.d_c_m - ahead) / span, 0.0, 1.0))

def wrap_pi_array(a: F64 | float) -> F64:
    return (np.asarray(a, dtype=np.float64) + math.pi) % (2.0 * math.pi) - math.pi
