"""A crossing guard from bearings: walkers on a collision course, whatever their range reads.

The network reads people 1.3-1.5x too far, and a walker on a collision course stays just outside
the stereo overlap (a walker at v_p meets a vehicle at v_h at a bearing of about atan(v_p / v_h):
27-37 deg for the moving preset), so its range is wrong in the seconds that matter. Its bearing
is right. A static surface at world azimuth a and range r drifts, as the vehicle moves at v,
at d(a)/dt = -(p x v) / r^2 (p: the surface from the vehicle, NED), away from the velocity; a
range misread by k only divides that drift by k. A face whose bearing holds (or moves the other
way) while a static one would visibly drift, and whose range closes, is on a collision course:
the classic constant-bearing, decreasing-range rule.

1. **Faces.** This frame's points (NED) within ``cross_range_m`` are split by bearing into the
   visible faces of objects (:func:`avoidance.tracks.segments`); faces wider than ``track_max_extent_m`` (walls, merged
   trunks) are left out. A face is its median azimuth and its nearest range.
2. **Tracks in bearing.** Each face continues the nearest track (in azimuth) within
   ``cross_az_gate_deg`` whose last range lies within ``cross_range_gate`` (relative); tracks
   unseen for ``cross_window_s`` are dropped.
3. **Test.** Over the last ``cross_window_s`` (at least ``cross_min_hits`` faces) the azimuth's
   and the range's least-squares slopes are fitted. The static drift expected there is computed
   from the vehicle's velocity and the face's read range. A track is a threat after
   ``cross_persist`` fits in a row where: the expected drift is at least ``cross_min_drift_dps``,
   the measured drift is less than ``cross_ratio`` of it (signed: inward counts as less), the
   range closes faster than 0.3 m/s, and the face reads between ``cross_min_range_m`` and
   ``cross_range_m`` (nearer, a turn behind it is no longer possible and a barrier would only
   stop the vehicle in the walker's line).
4. **Answer: pass behind it.** A threat lays a barrier (NED points every ``cross_step_m``) from
   the face's nearest point, perpendicular to the vehicle's velocity, across the vehicle's line
   of flight and ``cross_extend_m`` beyond it, kept for ``cross_hold_s`` (each track's last barrier
   only: older ones lie across where the walker was, which is where the vehicle goes); since the range reads
   up to 1.5x far, three more such lines start on the same bearing at shares of the read range
   down to ``cross_near_share`` (lines starting nearer than ``cross_min_line_m`` are left out). The walker comes from
   its own side of the line of flight and walks across it, so headings in front of it cross the
   barrier and headings behind it do not; the corridor law then picks one behind it, and brakes
   only if it cannot turn there. Stopping in the walker's line did not pay (docs/stack.md).

Off with ``cross_hold_s`` 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from avoidance.config import CorridorConfig
from avoidance.tracks import segments

F64 = NDArray[np.float64]

_MIN_CLOSING_MPS = 0.3  # a threat's range closes at least this fast
_MIN_SPEED_MPS = 0.5  # below this the vehicle's own drift says too little about bearings


@dataclass
class _BearingTrack:
    t_s: list[float] = field(default_factory=list)
    az: list[float] = field(default_factory=list)  # unwrapped along the track
    r: list[float] = field(default_factory=list)
    near_ne: tuple[float, float] = (0.0, 0.0)  # the face's nearest point when last seen
    flagged: int = 0  # consecutive fits that passed the test
    ident: int = 0


@dataclass
class Barrier:
    points_ne: F64
    until_ns: int


def faces(points_ne: F64, position_ne: tuple[float, float], cfg: CorridorConfig) -> list[tuple[float, float, F64]]:
    """This frame's faces narrower than ``track_max_extent_m``: (median azimuth [rad], nearest
    range [m], nearest point NED)."""
    lab, n = segments(points_ne, position_ne, cfg.model_copy(update={"track_range_m": cfg.cross_range_m}))
    out: list[tuple[float, float, F64]] = []
    if n == 0:
        return out
    d = points_ne - np.asarray(position_ne, dtype=np.float64)
    r = np.hypot(d[:, 0], d[:, 1])
    az = np.arctan2(d[:, 1], d[:, 0])
    for k in range(n):
        m = lab == k
        if not m.any():
            continue
        pk = points_ne[m]
        ext = float(np.max(np.ptp(pk, axis=0))) if len(pk) > 1 else 0.0
        if ext > cfg.track_max_extent_m:
            continue
        a0 = float(az[m][0])
        rel = (az[m] - a0 + math.pi) % (2.0 * math.pi) - math.pi
        i = int(np.argmin(r[m]))
        out.append((a0 + float(np.median(rel)), float(r[m][i]), pk[i].copy()))
    return out


def static_drift(az: float, r: float, velocity_ne: tuple[float, float]) -> float:
    """d(azimuth)/dt [rad/s] of a static point at azimuth ``az`` and range ``r`` from a vehicle
    flying ``velocity_ne``: -(p x v) / r^2 with p = r (cos az, sin az)."""
    pn, pe = r * math.cos(az), r * math.sin(az)
    return -(pn * velocity_ne[1] - pe * velocity_ne[0]) / max(r * r, 1e-6)


def _slope(t: F64, y: F64) -> float:
    tc = t - t.mean()
    den = float(np.dot(tc, tc))
    return 0.0 if den <= 0 else float(np.dot(tc, y - y.mean()) / den)


class CrossingGuard:
    """Bearing tracks of narrow faces and the barriers laid in front of walkers on a collision course."""

    def __init__(self, cfg: CorridorConfig) -> None:
        self.cfg = cfg
        self.tracks: list[_BearingTrack] = []
        self.barriers: dict[int, Barrier] = {}  # per track: the last one laid
        self._next_id = 0
        self.threats: list[tuple[float, float]] = []  # (azimuth, range) of this frame's threats

    def update(self, points_ne: F64, position_ne: tuple[float, float], t_ns: int,
               velocity_ne: tuple[float, float] | None) -> F64:
        """Take this frame's points (NED); return the barrier points in force (NED)."""
        cfg = self.cfg
        t_s = t_ns * 1e-9
        self._associate(faces(points_ne, position_ne, cfg), t_s)
        self.threats = []
        if velocity_ne is not None and math.hypot(*velocity_ne) >= _MIN_SPEED_MPS:
            for tr in self.tracks:
                if tr.t_s[-1] == t_s and self._test(tr, velocity_ne):
                    tr.flagged += 1
                    if tr.flagged >= cfg.cross_persist:
                        self.threats.append((tr.az[-1], tr.r[-1]))
                        self.barriers[tr.ident] = Barrier(self._barrier(tr.near_ne, position_ne, velocity_ne),
                                                          t_ns + int(cfg.cross_hold_s * 1e9))
                elif tr.t_s[-1] == t_s:
                    tr.flagged = 0
        self.barriers = {k: b for k, b in self.barriers.items() if b.until_ns > t_ns}
        if not self.barriers:
            return np.zeros((0, 2))
        return np.concatenate([b.points_ne for b in self.barriers.values()])

    def _associate(self, fs: list[tuple[float, float, F64]], t_s: float) -> None:
        cfg = self.cfg
        gate = math.radians(cfg.cross_az_gate_deg)
        self.tracks = [tr for tr in self.tracks if t_s - tr.t_s[-1] <= cfg.cross_window_s]
        pairs = []
        for fi, (a, r, _) in enumerate(fs):
            for ti, tr in enumerate(self.tracks):
                da = abs((a - tr.az[-1] + math.pi) % (2.0 * math.pi) - math.pi)
                if da <= gate and abs(r - tr.r[-1]) <= cfg.cross_range_gate * max(tr.r[-1], 1e-6):
                    pairs.append((da, fi, ti))
        used_f: set[int] = set()
        used_t: set[int] = set()
        for _, fi, ti in sorted(pairs):
            if fi in used_f or ti in used_t:
                continue
            used_f.add(fi)
            used_t.add(ti)
            a, r, p = fs[fi]
            tr = self.tracks[ti]
            tr.t_s.append(t_s)
            tr.az.append(tr.az[-1] + ((a - tr.az[-1] + math.pi) % (2.0 * math.pi) - math.pi))
            tr.r.append(r)
            tr.near_ne = (float(p[0]), float(p[1]))
            keep = [i for i, t in enumerate(tr.t_s) if t_s - t <= cfg.cross_window_s + 1e-9]
            tr.t_s, tr.az, tr.r = [tr.t_s[i] for i in keep], [tr.az[i] for i in keep], [tr.r[i] for i in keep]
        for fi, (a, r, p) in enumerate(fs):
            if fi not in used_f:
                self._next_id += 1
                self.tracks.append(_BearingTrack([t_s], [a], [r], (float(p[0]), float(p[1])), ident=self._next_id))

    def _test(self, tr: _BearingTrack, velocity_ne: tuple[float, float]) -> bool:
        """The collision-course test on a track's last ``cross_window_s``."""
        cfg = self.cfg
        if len(tr.t_s) < cfg.cross_min_hits or not cfg.cross_min_range_m <= tr.r[-1] <= cfg.cross_range_m:
            return False
        t, az, r = np.asarray(tr.t_s), np.asarray(tr.az), np.asarray(tr.r)
        if t[-1] - t[0] < 0.5 * cfg.cross_window_s:
            return False
        expect = static_drift(float(np.mean(az)), float(np.mean(r)), velocity_ne)
        if abs(expect) < math.radians(cfg.cross_min_drift_dps):
            return False
        ratio = _slope(t, az) / expect  # 1: static (k: read k times too far), <= 0: holds or moves inward
        return ratio < cfg.cross_ratio and _slope(t, r) < -_MIN_CLOSING_MPS

    def _barrier(self, near_ne: tuple[float, float], position_ne: tuple[float, float],
                 velocity_ne: tuple[float, float]) -> F64:
        """Points from the face, perpendicular to the velocity, across the line of flight and
        ``cross_extend_m`` beyond it (NED)."""
        cfg = self.cfg
        v = np.asarray(velocity_ne, dtype=np.float64)
        u = v / max(float(np.hypot(*v)), 1e-9)
        lat = np.array([-u[1], u[0]])  # left of the velocity
        x = np.asarray(position_ne, dtype=np.float64)
        out = []
        for share in np.linspace(cfg.cross_near_share, 1.0, 4):
            p = share * (np.asarray(near_ne, dtype=np.float64) - x)  # the face where it would be, read too far
            if float(np.hypot(*p)) < cfg.cross_min_line_m:
                continue  # a line through the vehicle itself would only stop it in the walker's way
            off = float(np.dot(p, lat))  # its offset from the line of flight (+: left)
            s = np.arange(0.0, abs(off) + cfg.cross_extend_m + 1e-9, cfg.cross_step_m)
            toward = -math.copysign(1.0, off) if off != 0 else 1.0
            out.append(x[None, :] + p[None, :] + (toward * s)[:, None] * lat[None, :])
        return np.concatenate(out) if out else np.zeros((0, 2))
