"""Moving obstacles: clusters of obstacle points tracked from frame to frame in NED.

The corridor law plans in a static world: a person walking across the path is planned
around where it is now, and walks into the corridor the vehicle chose. This module gives
each compact segment of this frame's obstacle points a velocity; the law then meets those
points where they will be when the vehicle gets there, up to ``predict_s`` ahead
(``avoidance.corridor.free_distance_moving``).

1. **Segments.** This frame's points (NED) within ``track_range_m`` are split by bearing
   around the vehicle into the visible faces of objects (:func:`segments`). Segments wider
   than ``track_max_extent_m`` are walls, hedges or merged trunks: they are not tracked
   (their centroid moves with what the view cuts of them, not with them).
2. **Association.** Each segment takes the nearest track whose predicted centroid lies
   within ``track_gate_m``, each track at most one segment (greedy, nearest pair first).
   Unmatched segments start tracks; tracks unmatched for ``track_window_s`` are dropped.
   A segment whose extent differs by more than ``track_width_jump_m`` from its track's last
   one is two objects merging or one splitting: its track starts again (the centroid jumps).
3. **Velocity.** The least-squares slope of the track's centroids over the last
   ``track_window_s`` (at least ``track_min_hits`` of them), less what range errors alone
   make (:meth:`MotionTracker._observable`). A track counts as moving after
   ``track_persist`` consecutive fits above ``track_min_speed_mps``.

Limits: motion along the vehicle's own velocity is not observable this way (a person
walking head-on is planned as static), and a segment merged with a trunk behind it is not
tracked.

:class:`GatherTracker` (``track_filter: gather``) replaces steps 2 and 3. The network's range
of a person jumps by about 0.2 m from frame to frame (median; 0.4 m at the 80th percentile),
so the person's face splits into two segments in a quarter of the frames, merges with a
neighbour in others, and a segment-to-track association swaps tracks about every other frame.
Instead, each track gathers this frame's face points within ``track_gather_m`` of where its
Kalman filter (constant velocity, filterpy) predicts it, most-seen tracks first, whatever the
segments say; their centroid updates the filter, whose measurement noise is long along the line
of sight (range) and narrow across it (bearing). Segments of points no track took start tracks.
Two guards keep a gathered part of something static from sliding into a walker (both off by
default): with ``track_edge_deg`` a track with a point that near the view's edge makes no fast
fit that frame (the edge cuts what is seen of it, and the cut moves with the vehicle), and with
``track_wide_m`` neither does one whose points lie in a segment wider than that (a beam, an
overhang or a wall, whose gathered 0.5 m slides along it as the view of it changes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from filterpy.kalman import KalmanFilter
from numpy.typing import NDArray

from avoidance.config import CorridorConfig

F64 = NDArray[np.float64]


@dataclass
class _Track:
    t_ns: list[int]
    c_ne: list[tuple[float, float]]
    missed_since_ns: int | None = None
    fast_fits: int = 0  # consecutive fits above track_min_speed_mps
    width_m: float = 0.0  # its segment's extent when last seen
    points_ne: F64 = field(default_factory=lambda: np.zeros((0, 2)))  # its segment's points when last seen
    velocity: F64 = field(default_factory=lambda: np.zeros(2))
    moving: bool = False

    def predict(self, t_ns: int) -> F64:
        dt = (t_ns - self.t_ns[-1]) * 1e-9
        return np.asarray(self.c_ne[-1]) + self.velocity * dt


def segments(points_ne: F64, position_ne: tuple[float, float], cfg: CorridorConfig) -> tuple[NDArray[np.int32], int]:
    """Obstacle segments of one frame: label per point (−1: in none) and their number.

    Around the vehicle, bearings are binned by ``track_bin_deg``; each bin keeps its nearest
    point within ``track_range_m``. Neighbouring bins whose nearest ranges differ by less than
    max(0.3 m, 15 %) form one segment (an object's visible face); the points of a bin that lie
    within 0.4 m behind its nearest one belong to it. The nearest range per bearing is what
    the network and stereo get right; the points behind it smear along the ray."""
    lab = np.full(len(points_ne), -1, dtype=np.int32)
    if len(points_ne) == 0:
        return lab, 0
    d = points_ne - np.asarray(position_ne, dtype=np.float64)
    r = np.hypot(d[:, 0], d[:, 1])
    nb = max(4, int(round(360.0 / cfg.track_bin_deg)))
    bi = np.floor((np.arctan2(d[:, 1], d[:, 0]) + math.pi) / (2.0 * math.pi) * nb).astype(np.int64) % nb
    rmin = np.full(nb, np.inf)
    np.minimum.at(rmin, bi, np.where(r <= cfg.track_range_m, r, np.inf))
    occ = np.isfinite(rmin)
    if not occ.any():
        return lab, 0
    seg = np.full(nb, -1, dtype=np.int64)
    start = 0 if occ.all() else int(np.argmin(occ))  # begin on an empty bin: segments do not wrap
    k, prev = -1, -1
    for j in range(nb):
        i = (start + j) % nb
        if not occ[i]:
            prev = -1
            continue
        if prev < 0 or abs(rmin[i] - rmin[prev]) > max(0.3, 0.15 * rmin[i]):
            k += 1
        seg[i] = k
        prev = i
    member = occ[bi] & (r <= rmin[bi] + 0.4) & (r <= cfg.track_range_m)
    lab[member] = seg[bi[member]]
    return lab, k + 1


def in_wide_segment(points_ne: F64, lab: NDArray[np.int32], member: NDArray[np.bool_], wide_m: float) -> bool:
    """Whether any segment (``lab``, :func:`segments`) that holds a point of ``member`` is wider
    than ``wide_m`` (its largest extent in N or E): the points a track gathered are then part of
    something larger, a beam, an overhang or a wall, whose gathered centroid slides with the
    track's gate along it while the object stands still."""
    for s in np.unique(lab[member]):
        if s < 0:
            continue
        sp = points_ne[lab == s]
        if float(np.max(sp.max(axis=0) - sp.min(axis=0))) > wide_m:
            return True
    return False


def at_view_edge(points_ne: F64, position_ne: F64, view: tuple[float, float] | None, edge_deg: float
                 ) -> NDArray[np.bool_]:
    """Which points lie within ``edge_deg`` of the edge of the view (``view``: yaw, half the
    horizontal field of view, rad) seen from ``position_ne``; none when ``edge_deg`` is 0 or the
    view is not known."""
    if edge_deg <= 0 or view is None or not len(points_ne):
        return np.zeros(len(points_ne), dtype=bool)
    yaw, half = view
    bearing = np.arctan2(points_ne[:, 1] - position_ne[1], points_ne[:, 0] - position_ne[0]) - yaw
    off = np.abs((bearing + math.pi) % (2.0 * math.pi) - math.pi)
    return np.asarray(off >= half - math.radians(edge_deg), dtype=bool)


def slowest_speed(v: F64, velocity_ne: tuple[float, float] | None, scale_error: float) -> float:
    """The slowest speed that explains the apparent velocity ``v`` of an object when the range
    may be read (1 + ε) times the truth, |ε| ≤ ``scale_error``: a static object then seems to
    move at −ε times the vehicle's velocity, so the object's own is (v + ε·v_vehicle)/(1 + ε)."""
    veh = np.zeros(2) if velocity_ne is None else np.asarray(velocity_ne, dtype=np.float64)
    eps = np.linspace(-scale_error, scale_error, 13)
    cand = (np.asarray(v, dtype=np.float64)[None, :] + eps[:, None] * veh[None, :]) / (1.0 + eps[:, None])
    return float(np.min(np.hypot(cand[:, 0], cand[:, 1])))


def cross_speed(centre_ne: F64, velocity_ne: F64, position_ne: tuple[float, float]) -> float:
    """The speed (m/s) of an object at ``centre_ne`` moving at ``velocity_ne`` across the line of
    sight from ``position_ne``. The network's range noise moves a static face along the line of
    sight; a walker crossing the vehicle's path moves mostly across it. An object at the vehicle's
    own position has no line of sight: its whole speed counts."""
    los = np.asarray(centre_ne, dtype=np.float64) - np.asarray(position_ne, dtype=np.float64)
    v = np.asarray(velocity_ne, dtype=np.float64)
    r = float(np.hypot(los[0], los[1]))
    if r < 1e-6:
        return float(np.hypot(v[0], v[1]))
    return abs(float(v[1] * los[0] - v[0] * los[1])) / r


def walker_states(states: list[tuple[int, F64, F64, int]], position_ne: tuple[float, float],
                  cfg: CorridorConfig) -> list[tuple[int, F64, F64]]:
    """The moving tracks (``moving_states()``) that the evader keeps clear of, as (time seen ns,
    centre NED, velocity NED): those fast for ``evade_min_fits`` fits in a row, no faster than
    ``evade_max_speed_mps`` and moving at least ``evade_min_cross_mps`` across the line of sight
    from the vehicle at ``position_ne``."""
    return [(t0, c0, v0) for t0, c0, v0, fits in states
            if fits >= cfg.evade_min_fits and float(np.hypot(v0[0], v0[1])) <= cfg.evade_max_speed_mps
            and cross_speed(c0, v0, position_ne) >= cfg.evade_min_cross_mps]


def _points_now(tracks: list[tuple[F64, int, F64]], now_ns: int) -> tuple[F64, F64]:
    """Each track's points (as last seen at its time, ns) moved along its velocity to
    ``now_ns``, and each point's velocity (NED)."""
    pts = [p + (now_ns - t0) * 1e-9 * v[None, :] for p, t0, v in tracks if len(p)]
    vel = [np.broadcast_to(v, p.shape) for p, _t0, v in tracks if len(p)]
    if not pts:
        return np.zeros((0, 2)), np.zeros((0, 2))
    return np.concatenate(pts), np.concatenate(vel)


def _moving_mask(lab: NDArray[np.int32], ids: NDArray[np.int64], matched: list[tuple[int, _Track]]) -> NDArray[np.bool_]:
    """This frame's points whose segment continued a moving track (segment ``ci`` is label
    ``ids[ci]``)."""
    mask = np.zeros(len(lab), dtype=bool)
    for ci, tr in matched:
        if tr.moving:
            mask |= lab == ids[ci]
    return mask


class MotionTracker:
    """Tracks of this frame's obstacle clusters (NED) and their velocities."""

    def __init__(self, cfg: CorridorConfig) -> None:
        self.cfg = cfg
        self.tracks: list[_Track] = []
        self._t_ns = 0
        #: this frame's points (of the last update) that belong to a moving track
        self.moving_mask: NDArray[np.bool_] = np.zeros(0, dtype=bool)

    def update(self, points_ne: F64, position_ne: tuple[float, float], t_ns: int,
               velocity_ne: tuple[float, float] | None = None) -> None:
        """Segment this frame's points (NED), continue or start tracks, refit velocities."""
        cfg = self.cfg
        lab, n = segments(points_ne, position_ne, cfg)
        self._t_ns = t_ns
        cents = np.zeros((0, 2))
        ids = np.zeros(0, dtype=np.int64)
        widths = np.zeros(0)
        member = lab >= 0
        if n and member.any():
            lm, pm = lab[member], points_ne[member]
            cnt = np.bincount(lm, minlength=n).astype(np.float64)
            with np.errstate(invalid="ignore", divide="ignore"):
                cen = np.stack([np.bincount(lm, pm[:, i], minlength=n) for i in (0, 1)], axis=1) / cnt[:, None]
            lo = np.full((n, 2), np.inf)
            hi = np.full((n, 2), -np.inf)
            np.minimum.at(lo, lm, pm)
            np.maximum.at(hi, lm, pm)
            width = np.max(hi - lo, axis=1)
            small = (cnt > 0) & (width <= cfg.track_max_extent_m)
            cents, ids, widths = cen[small], np.flatnonzero(small), width[small]
        window_ns = int(cfg.track_window_s * 1e9)
        free_tracks = list(self.tracks)
        used_c: set[int] = set()
        used_t: set[int] = set()
        matched: list[tuple[int, _Track]] = []
        if len(cents) and free_tracks:
            preds = np.stack([tr.predict(t_ns) for tr in free_tracks])
            dist = np.hypot(cents[:, None, 0] - preds[None, :, 0], cents[:, None, 1] - preds[None, :, 1])
            cand = np.argwhere(dist <= cfg.track_gate_m)
            order = np.argsort(dist[cand[:, 0], cand[:, 1]], kind="stable")
            for ci, ti in cand[order].tolist():
                if ci in used_c or ti in used_t:
                    continue
                used_c.add(ci)
                used_t.add(ti)
                tr = free_tracks[ti]
                if abs(float(widths[ci]) - tr.width_m) > cfg.track_width_jump_m:
                    # two objects merged into one segment, or one split: a new object
                    tr.t_ns, tr.c_ne, tr.fast_fits = [], [], 0
                tr.width_m = float(widths[ci])
                tr.t_ns.append(t_ns)
                tr.c_ne.append((float(cents[ci][0]), float(cents[ci][1])))
                tr.missed_since_ns = None
                tr.points_ne = points_ne[lab == ids[ci]]
                self._fit(tr, position_ne, t_ns, velocity_ne)
                matched.append((ci, tr))
        self.moving_mask = _moving_mask(lab, ids, matched)
        kept: list[_Track] = []
        for ti, tr in enumerate(free_tracks):
            if ti not in used_t:
                tr.missed_since_ns = tr.missed_since_ns if tr.missed_since_ns is not None else t_ns
                if t_ns - tr.missed_since_ns >= window_ns:
                    continue
            kept.append(tr)
        for ci, c in enumerate(cents):
            if ci not in used_c:
                kept.append(_Track([t_ns], [(float(c[0]), float(c[1]))], points_ne=points_ne[lab == ids[ci]],
                                   width_m=float(widths[ci])))
        self.tracks = kept

    def _fit(self, tr: _Track, position_ne: tuple[float, float], t_ns: int,
             velocity_ne: tuple[float, float] | None) -> None:
        cfg = self.cfg
        horizon = t_ns - int(cfg.track_window_s * 1e9)
        keep = [i for i, t in enumerate(tr.t_ns) if t >= horizon]
        tr.t_ns = [tr.t_ns[i] for i in keep]
        tr.c_ne = [tr.c_ne[i] for i in keep]
        tr.velocity, slowest = np.zeros(2), 0.0
        if len(tr.t_ns) >= cfg.track_min_hits:
            t = (np.asarray(tr.t_ns, dtype=np.float64) - tr.t_ns[-1]) * 1e-9
            c = np.asarray(tr.c_ne)
            tc = t - t.mean()
            stt = float(tc @ tc)
            if stt > 0:
                tr.velocity, slowest = self._observable(tc, stt, c, position_ne, velocity_ne)
        fast = slowest >= cfg.track_min_speed_mps
        tr.fast_fits = tr.fast_fits + 1 if fast else 0
        tr.moving = tr.fast_fits >= cfg.track_persist

    def _observable(self, tc: F64, stt: float, c: F64, position_ne: tuple[float, float],
                    velocity_ne: tuple[float, float] | None) -> tuple[F64, float]:
        """The object's velocity (the centroids' least-squares slope, its noisy part along the
        line of sight shrunk) and the slowest speed that explains that slope.

        Two errors move a static object's centroid: range noise, along the line of sight (that
        component shrinks by 3 of its standard errors), and a range scale read (1 + ε) times
        the truth, which makes the slope (1 + ε)·v − ε·v_vehicle. With |ε| up to
        ``track_scale_error`` the slowest speed is the smallest |slope + ε·v_vehicle|/(1 + ε):
        only that decides whether the object moves."""
        slope: F64 = (tc @ (c - c.mean(axis=0))) / stt
        resid = c - c.mean(axis=0) - np.outer(tc, slope)
        los = c[-1] - np.asarray(position_ne, dtype=np.float64)
        r = float(np.hypot(*los))
        u = los / r if r > 1e-6 else np.array([1.0, 0.0])
        v_r = float(slope @ u)
        res_r = resid @ u
        se_r = math.sqrt(float(res_r @ res_r) / max(1, len(tc) - 2) / stt)
        v = slope + (math.copysign(max(0.0, abs(v_r) - 3.0 * se_r), v_r) - v_r) * u
        v = np.asarray(v, dtype=np.float64)
        return v, slowest_speed(v, velocity_ne, self.cfg.track_scale_error)

    def moving_points(self) -> tuple[F64, F64]:
        """The moving tracks' segment points where they are now, and each point's velocity
        (NED). A moving track missed this frame (for less than ``track_window_s``) gives its
        points as last seen, moved along its velocity since."""
        return _points_now([(tr.points_ne, tr.t_ns[-1], tr.velocity) for tr in self.tracks if tr.moving], self._t_ns)

    def moving_tracks(self) -> list[tuple[tuple[float, float], tuple[float, float]]]:
        """(last centroid NED, velocity NED) of the moving tracks."""
        return [(tr.c_ne[-1], (float(tr.velocity[0]), float(tr.velocity[1]))) for tr in self.tracks if tr.moving]

    def moving_states(self) -> list[tuple[int, F64, F64, int]]:
        """(time last seen ns, centre NED then, velocity NED, fast fits in a row) of the moving tracks."""
        return [(tr.t_ns[-1], np.asarray(tr.c_ne[-1], dtype=np.float64), tr.velocity, tr.fast_fits)
                for tr in self.tracks if tr.moving]


_H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
_INITIAL_VELOCITY_SIGMA_MPS = 1.5  # a new track's velocity: unknown, about a walker's


@dataclass
class _KTrack:
    kf: KalmanFilter  # state (n, e, v_n, v_e), NED
    t_ns: int  # last update
    hits: int = 1
    fast_fits: int = 0
    moving: bool = False
    points_ne: F64 = field(default_factory=lambda: np.zeros((0, 2)))  # its points when last seen

    @property
    def centre(self) -> F64:
        return np.asarray(self.kf.x[:2], dtype=np.float64)

    @property
    def velocity(self) -> F64:
        return np.asarray(self.kf.x[2:4], dtype=np.float64)


class GatherTracker:
    """``track_filter: gather``: tracks that gather their own points (module docstring). The
    same outputs as :class:`MotionTracker`."""

    def __init__(self, cfg: CorridorConfig) -> None:
        self.cfg = cfg
        self.tracks: list[_KTrack] = []
        self._t_ns: int | None = None
        #: this frame's points (of the last update) that belong to a moving track
        self.moving_mask: NDArray[np.bool_] = np.zeros(0, dtype=bool)

    def _noise(self, z: F64, position_ne: F64) -> F64:
        """Measurement covariance of a centroid at ``z``: range noise along the line of sight,
        bearing noise across it."""
        cfg = self.cfg
        los = z - position_ne
        r = max(0.3, float(np.hypot(*los)))
        u = los / r
        rot = np.array([[u[0], -u[1]], [u[1], u[0]]])
        sr = cfg.track_range_sigma_m + cfg.track_range_sigma_rel * r
        sc = r * math.radians(cfg.track_bearing_sigma_deg) + 0.03
        return np.asarray(rot @ np.diag([sr * sr, sc * sc]) @ rot.T, dtype=np.float64)

    def _predict(self, t_ns: int) -> None:
        dt = 0.0 if self._t_ns is None else (t_ns - self._t_ns) * 1e-9
        self._t_ns = t_ns
        if dt <= 0:
            return
        f_mat = np.array([[1.0, 0.0, dt, 0.0], [0.0, 1.0, 0.0, dt], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
        q = np.kron(np.array([[dt**3 / 3.0, dt**2 / 2.0], [dt**2 / 2.0, dt]]) * self.cfg.track_accel_psd, np.eye(2))
        for tr in self.tracks:
            tr.kf.predict(F=f_mat, Q=q)

    def update(self, points_ne: F64, position_ne: tuple[float, float], t_ns: int,
               velocity_ne: tuple[float, float] | None = None, view: tuple[float, float] | None = None) -> None:
        """Predict every track to ``t_ns``, let each gather its points (most hits first), start
        tracks from the segments left, drop tracks unseen for ``track_window_s``. ``view``:
        (yaw, half the horizontal field of view), rad, for ``track_edge_deg``."""
        cfg = self.cfg
        pos = np.asarray(position_ne, dtype=np.float64)
        lab, n = segments(points_ne, position_ne, cfg)
        face = lab >= 0
        at_edge = at_view_edge(points_ne, pos, view, cfg.track_edge_deg)
        self._predict(t_ns)
        taken = np.zeros(len(points_ne), dtype=bool)
        self.moving_mask = np.zeros(len(points_ne), dtype=bool)
        seen: set[int] = set()
        for ti in sorted(range(len(self.tracks)), key=lambda i: -self.tracks[i].hits):
            tr = self.tracks[ti]
            if not len(points_ne):
                break
            c = tr.centre
            m = face & ~taken & (np.hypot(points_ne[:, 0] - c[0], points_ne[:, 1] - c[1]) < cfg.track_gather_m)
            if int(m.sum()) < cfg.track_min_points:
                continue
            z = points_ne[m].mean(axis=0)
            tr.kf.update(z, R=self._noise(z, pos))
            taken |= m
            seen.add(ti)
            tr.t_ns, tr.hits, tr.points_ne = t_ns, tr.hits + 1, points_ne[m]
            fast = tr.hits >= cfg.track_min_hits and (
                slowest_speed(tr.velocity, velocity_ne, cfg.track_scale_error) >= cfg.track_min_speed_mps) and not (
                bool(at_edge[m].any())
                or (cfg.track_wide_m > 0 and in_wide_segment(points_ne, lab, m, cfg.track_wide_m)))
            tr.fast_fits = tr.fast_fits + 1 if fast else 0
            tr.moving = tr.fast_fits >= cfg.track_persist
            if tr.moving:
                self.moving_mask |= m
        window_ns = int(cfg.track_window_s * 1e9)
        alive = [tr for ti, tr in enumerate(self.tracks) if ti in seen or t_ns - tr.t_ns < window_ns]
        kept: list[_KTrack] = []
        for tr in sorted(alive, key=lambda k: -k.hits):  # two tracks on one object: the younger goes
            if all(float(np.hypot(*(tr.centre - o.centre))) >= cfg.track_gather_m for o in kept):
                kept.append(tr)
        for s in range(n):
            m = (lab == s) & ~taken
            if int(m.sum()) < cfg.track_min_points:
                continue
            sp = points_ne[m]
            if float(np.max(sp.max(axis=0) - sp.min(axis=0))) > cfg.track_max_extent_m:
                continue
            z = sp.mean(axis=0)
            kf = KalmanFilter(dim_x=4, dim_z=2)
            kf.x = np.array([z[0], z[1], 0.0, 0.0])
            kf.H = _H
            kf.P = np.zeros((4, 4))
            kf.P[:2, :2] = self._noise(z, pos)
            kf.P[2:, 2:] = np.eye(2) * _INITIAL_VELOCITY_SIGMA_MPS**2
            kept.append(_KTrack(kf, t_ns, points_ne=sp))
        self.tracks = kept

    def moving_points(self) -> tuple[F64, F64]:
        """As :meth:`MotionTracker.moving_points`: the moving tracks' points where they are now."""
        now = self._t_ns if self._t_ns is not None else 0
        return _points_now([(tr.points_ne, tr.t_ns, tr.velocity) for tr in self.tracks if tr.moving], now)

    def moving_tracks(self) -> list[tuple[tuple[float, float], tuple[float, float]]]:
        """(centre NED, velocity NED) of the moving tracks."""
        return [((float(tr.centre[0]), float(tr.centre[1])), (float(tr.velocity[0]), float(tr.velocity[1])))
                for tr in self.tracks if tr.moving]

    def moving_states(self) -> list[tuple[int, F64, F64, int]]:
        """(time seen ns, centre NED, velocity NED, fast fits in a row) of the moving tracks seen
        this frame (one the frame missed is the walker memory's to coast: avoidance/evade.py)."""
        now = self._t_ns if self._t_ns is not None else 0
        return [(now, tr.centre, tr.velocity, tr.fast_fits) for tr in self.tracks if tr.moving and tr.t_ns == now]
