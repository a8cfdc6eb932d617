"""Walkers met by a velocity search: get out of a walker's way instead of braking in it.

The corridor law turns and brakes for what is in front of it. A walker crossing the path at
1-1.5 m/s holds a constant bearing of 27-40° while it closes (docs/stack.md, ninth session);
the law brakes for it late, and a vehicle that brakes from 2 m/s needs about 1.8 m to stop,
so it stops in the walker's line and is walked into from the side. Stopping and slowing
were both tried and made it worse.

This module checks the law's commanded velocity against the tracked walkers
(avoidance/tracks.py) over ``evade_s`` seconds, with the vehicle's own dynamics: the present
velocity held for ``reaction_s``, then a first-order approach to the command with time
constant ``brake_tau_s`` (PX4's velocity loop, the same model the law's braking uses). Each
walker moves at its track's velocity. When the command keeps every walker at least
``evade_margin_m`` (grown by ``evade_margin_growth_mps`` per second ahead, for the velocity's
error) outside the vehicle's and the walker's radii, it is kept. Otherwise the command is
replaced by the velocity nearest to it, on a grid of directions and speeds, that keeps that
clearance and that the static obstacles allow (``max_speed``: the speed the law could stop
from along that direction), less ``clear_gain`` per metre of clearance beyond it (up to
``clear_cap_m``: a wider berth is worth some deviation, the walker's velocity is uncertain);
if none keeps it, by the one whose least clearance is largest.
With ``evade_speed_error`` e and ``evade_heading_error_deg`` a, each walker is planned against
several velocity hypotheses (:func:`velocity_hypotheses`: its track's speed times 1 − e, 1 and
1 + e, along its track's direction turned −a, 0 and +a): a velocity keeps the walker clear only
if it keeps every hypothesis clear. The tracker's speeds spread 0.77-1.22 times the truth
(p10-p90) and its directions 12° (median; docs/stack.md, twenty-eighth session).
The nose keeps the law's course, so the cameras keep looking where the law looks.

Pure functions; the state (walkers kept beyond the view for ``evade_coast_s``) lives in
:class:`WalkerMemory`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class EvadeParams:
    horizon_s: float = 3.0
    step_s: float = 0.1
    reaction_s: float = 0.3
    tau_s: float = 0.6
    vehicle_radius_m: float = 0.35
    walker_radius_m: float = 0.35
    margin_m: float = 0.3
    margin_growth_mps: float = 0.15
    v_max_mps: float = 2.0
    directions: int = 24
    clear_gain: float = 0.0  # per metre of clearance beyond the margin (up to clear_cap_m), in m/s of deviation
    clear_cap_m: float = 1.0
    speeds: tuple[float, ...] = (0.5, 1.0, 1.5, 2.0)
    speed_error: float = 0.0  # a walker may be this share faster or slower than its track says
    heading_error_deg: float = 0.0  # and walk this much to either side of its track's direction


def displacement(v0: F64, u: F64, t: F64, reaction_s: float, tau_s: float) -> F64:
    """The vehicle's displacement (M, T, 2) at times ``t`` (T,) for each commanded velocity of
    ``u`` (M, 2): its velocity ``v0`` held for ``reaction_s``, then
    ``v(t') = u + (v0 − u)·exp(−t'/τ)``."""
    tt = np.asarray(t, dtype=np.float64)[None, :, None]
    tr = np.minimum(tt, reaction_s)
    ta = np.maximum(tt - reaction_s, 0.0)
    decay = tau_s * (1.0 - np.exp(-ta / tau_s))
    v0b, ub = np.asarray(v0, dtype=np.float64)[None, None, :], np.asarray(u, dtype=np.float64)[:, None, :]
    return np.asarray(v0b * tr + ub * ta + (v0b - ub) * decay, dtype=np.float64)


def velocity_hypotheses(walkers_p: F64, walkers_v: F64, speed_error: float,
                        heading_error_deg: float) -> tuple[F64, F64]:
    """Each walker once per velocity it may have: its track's velocity scaled by 1 − e, 1 and
    1 + e (``speed_error``) and turned by −a, 0 and +a (``heading_error_deg``), the
    distinct ones only (none of either error: the walkers as given). The tracker's speed is
    within ±20 % of the truth for 80 % of walker frames, its direction within 32°
    (docs/stack.md, twenty-eighth session), an error that grows along the walker's path."""
    scales = (1.0,) if speed_error <= 0 else (1.0 - speed_error, 1.0, 1.0 + speed_error)
    turns = (0.0,) if heading_error_deg <= 0 else (-math.radians(heading_error_deg), 0.0, math.radians(heading_error_deg))
    if len(scales) * len(turns) == 1 or len(walkers_p) == 0:
        return walkers_p, walkers_v
    ps, vs = [], []
    for k in scales:
        for a in turns:
            c, s = math.cos(a), math.sin(a)
            rot = np.array([[c, -s], [s, c]])
            ps.append(walkers_p)
            vs.append(k * (walkers_v @ rot.T))
    return np.concatenate(ps), np.asarray(np.concatenate(vs), dtype=np.float64)


def clearances(cands: F64, v0: F64, walkers_p: F64, walkers_v: F64, p: EvadeParams) -> F64:
    """Per candidate velocity (M, 2): the least clearance over the horizon to any walker, under
    any of its velocity hypotheses (:func:`velocity_hypotheses`), less the margin that grows
    with time (m; < 0: too near)."""
    walkers_p, walkers_v = velocity_hypotheses(np.asarray(walkers_p, dtype=np.float64),
                                               np.asarray(walkers_v, dtype=np.float64),
                                               p.speed_error, p.heading_error_deg)
    t = np.arange(0.0, p.horizon_s + 1e-9, p.step_s)
    x = displacement(v0, cands, t, p.reaction_s, p.tau_s)  # (M, T, 2)
    q = walkers_p[:, None, :] + walkers_v[:, None, :] * t[None, :, None]  # (N, T, 2)
    d = np.linalg.norm(x[:, None, :, :] - q[None, :, :, :], axis=3)  # (M, N, T)
    need = p.vehicle_radius_m + p.walker_radius_m + p.margin_m + p.margin_growth_mps * t
    return np.asarray((d - need[None, None, :]).min(axis=(1, 2)), dtype=np.float64)


def candidate_velocities(p: EvadeParams) -> F64:
    """Hover, and each speed of ``p.speeds`` along ``p.directions`` directions (body frame;
    ``directions`` even), mirror-symmetric about the nose to the last bit."""
    half = p.directions // 2
    ang = np.arange(half + 1) * (2.0 * math.pi / p.directions)  # 0..180°, and their mirrors: exactly symmetric
    unit = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    unit = np.concatenate([unit, unit[1:half] * np.array([1.0, -1.0])])
    return np.concatenate([np.zeros((1, 2))] + [s * unit for s in p.speeds])


def evade(
    u_cmd: F64,
    v0: F64,
    walkers_p: F64,
    walkers_v: F64,
    max_speed: Callable[[F64], F64],
    p: EvadeParams,
) -> tuple[F64, float] | None:
    """The velocity to fly instead of ``u_cmd`` (body frame, forward/right, m/s), and its least
    clearance; None when ``u_cmd`` keeps every walker clear (or there are none).

    ``v0``: the vehicle's velocity now; ``walkers_p``/``walkers_v``: the walkers' centres
    relative to the vehicle and their velocities (N, 2); ``max_speed(bearings)``: the
    highest speed the static obstacles allow along each bearing (rad, body frame)."""
    u_cmd = np.asarray(u_cmd, dtype=np.float64)
    v0 = np.asarray(v0, dtype=np.float64)
    if len(walkers_p) == 0:
        return None
    if float(clearances(u_cmd[None, :], v0, walkers_p, walkers_v, p)[0]) >= 0.0:
        return None
    cands = candidate_velocities(p)
    spd = np.hypot(cands[:, 0], cands[:, 1])
    bearing = np.arctan2(cands[:, 1], cands[:, 0])
    allowed = (spd <= 1e-9) | (spd <= np.asarray(max_speed(bearing), dtype=np.float64) + 1e-9)
    cands, spd = cands[allowed], spd[allowed]
    clear = clearances(cands, v0, walkers_p, walkers_v, p)
    dev = np.hypot(cands[:, 0] - u_cmd[0], cands[:, 1] - u_cmd[1])
    ok = clear >= 0.0
    if ok.any():
        # nearest to the command; exact ties (a candidate and its mirror about the command) to
        # the faster, then the clearer, then the first: deterministic, and mirrored for a mirrored walker
        cost = np.where(ok, dev - p.clear_gain * np.minimum(clear, p.clear_cap_m), np.inf)
        order = np.lexsort((-clear, -spd, cost))
    else:
        order = np.lexsort((dev, -clear))
    k = int(order[0])
    return cands[k].copy(), float(clear[k])


@dataclass
class WalkerMemory:
    """Moving tracks, kept for ``coast_s`` after the tracker loses them (a walker that left the
    view keeps walking), each extrapolated at its last velocity. NED."""

    coast_s: float
    _kept: list[tuple[int, F64, F64]] = field(default_factory=list)  # (t_ns seen, centre, velocity)

    def update(self, tracks: list[tuple[int, F64, F64]], t_ns: int, match_m: float = 1.5) -> tuple[F64, F64]:
        """This frame's walkers: ``tracks`` (time last seen, centre NED then, velocity NED) and
        those kept from earlier frames that no track of this frame continues (within
        ``match_m`` of where it would be now); returns (centres now, velocities)."""
        now = [(int(t0), np.asarray(c, dtype=np.float64), np.asarray(v, dtype=np.float64)) for t0, c, v in tracks]

        def at(t0: int, c: F64, v: F64) -> F64:
            return np.asarray(c + v * ((t_ns - t0) * 1e-9), dtype=np.float64)

        kept: list[tuple[int, F64, F64]] = []
        for t0, c0, v0 in self._kept:
            if (t_ns - t0) * 1e-9 > self.coast_s:
                continue
            pred = at(t0, c0, v0)
            if any(float(np.hypot(*(at(t1, c1, v1) - pred))) <= match_m for t1, c1, v1 in now):
                continue
            kept.append((t0, c0, v0))
        self._kept = now + kept
        if not self._kept:
            return np.zeros((0, 2)), np.zeros((0, 2))
        return np.stack([at(*k) for k in self._kept]), np.stack([k[2] for k in self._kept])
