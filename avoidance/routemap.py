"""A route to the goal over what the vehicle has seen: an occupancy grid (NED, level, the flight
band) and a shortest path on it (``corridor.route_cell_m > 0``; off by default).

The corridor law (avoidance/corridor.py) picks, every frame, the feasible heading nearest the
goal's bearing among those the cameras show now. Where a wall stands across the way, the goal's
bearing points at the wall: the vehicle flies along it, past a gap it saw from the side, and back
(narrow_passage: path 3.4 × the straight line, timeouts at 60 s). This module keeps every
obstacle point the law was given in a grid, and gives the law the bearing of the shortest path
to the goal instead of the goal's bearing; the law still decides what is free *now*.

* A cell's score gains 1 in every frame that has a point in it (up to ``route_hit_cap``) and
  loses ``route_clear`` in every frame whose view sees through it (the frame's nearest point on
  that bearing is farther): a surface seen again and again stays, a wrong reading is erased as
  soon as the cameras look there again. Cells with score ≥ ``route_hits`` are occupied.
* Occupied cells are grown by ``route_radius_m`` (impassable) and cost more up to
  ``route_soft_m`` beyond (the path keeps to the middle of a gap); unknown cells are free.
* The path's cost-to-go is computed from the goal over the grid (8-connected, scikit-image's
  minimum-cost-path); the route bearing points at the path's point ``route_lookahead_m`` along
  it. No path (the goal walled in as far as the map knows): no route, the law uses the goal.

The grid covers the start-goal segment's bounding box grown by ``route_margin_m``; outside it
the law uses the goal's bearing. avoidance/corridor.py decides when the route is used
(``route_goal_first``: only while the goal's own bearing is not feasible) and whether a route far
off the nose stops the vehicle to turn to it (``route_turn_deg``). docs/stack.md, "Twenty-fourth
session", has what it flew: through the gaps with true depth, into their edges with the CNN, and
round the forest more often than the default (so it is off).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray
from skimage.graph import MCP_Geometric

F64 = NDArray[np.float64]


@dataclass
class RouteMap:
    """The grid, its last plan and the route bearing it gives."""

    cell_m: float
    margin_m: float
    hits: float
    hit_cap: float
    clear: float
    radius_m: float
    soft_m: float
    soft_cost: float
    lookahead_m: float
    range_m: float
    view_margin_rad: float = math.radians(2.0)  # cells this near the view's edge are not cleared
    switch_ratio: float = 1.1  # a new path replaces the previous one when this much cheaper ...
    switch_m: float = 1.5  # ... and by this much
    _path_rc: NDArray[np.int64] = field(default_factory=lambda: np.zeros((0, 2), dtype=np.int64))
    origin_ne: tuple[float, float] | None = None
    goal_ne: tuple[float, float] | None = None
    score: NDArray[np.float32] = field(default_factory=lambda: np.zeros((0, 0), dtype=np.float32))
    last_path_ne: F64 = field(default_factory=lambda: np.zeros((0, 2)))  # the last plan (for logs/tests)

    # -- the grid ------------------------------------------------------------------------
    def reset(self, start_ne: tuple[float, float], goal_ne: tuple[float, float]) -> None:
        """A grid over the start-goal box grown by ``margin_m`` (all unknown)."""
        lo_n = min(start_ne[0], goal_ne[0]) - self.margin_m
        lo_e = min(start_ne[1], goal_ne[1]) - self.margin_m
        hi_n = max(start_ne[0], goal_ne[0]) + self.margin_m
        hi_e = max(start_ne[1], goal_ne[1]) + self.margin_m
        rows = max(2, int(math.ceil((hi_n - lo_n) / self.cell_m)))
        cols = max(2, int(math.ceil((hi_e - lo_e) / self.cell_m)))
        self.origin_ne = (lo_n, lo_e)
        self.goal_ne = goal_ne
        self.score = np.zeros((rows, cols), dtype=np.float32)

    def cell_of(self, ne: F64) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.bool_]]:
        """Row, column and inside-the-grid mask of NED points ``(N, 2)``."""
        assert self.origin_ne is not None
        r = np.floor((ne[:, 0] - self.origin_ne[0]) / self.cell_m).astype(np.int64)
        c = np.floor((ne[:, 1] - self.origin_ne[1]) / self.cell_m).astype(np.int64)
        inside = (r >= 0) & (r < self.score.shape[0]) & (c >= 0) & (c < self.score.shape[1])
        return r, c, inside

    def centre_of(self, r: NDArray[np.int64] | int, c: NDArray[np.int64] | int) -> tuple[F64, F64]:
        assert self.origin_ne is not None
        return (self.origin_ne[0] + (np.asarray(r) + 0.5) * self.cell_m,
                self.origin_ne[1] + (np.asarray(c) + 0.5) * self.cell_m)

    def occupied(self) -> NDArray[np.bool_]:
        return np.asarray(self.score >= self.hits)

    def update(self, points_fr: F64, position_ne: tuple[float, float], yaw_rad: float, goal_ne: tuple[float, float],
               view_half_rad: float, bin_rad: float = math.radians(2.0)) -> None:
        """Add one frame: ``points_fr`` are its obstacle points (body frame, forward/right, level),
        seen from ``position_ne`` with heading ``yaw_rad`` over ±``view_half_rad``."""
        if self.origin_ne is None or self.goal_ne != goal_ne:
            self.reset(position_ne, goal_ne)
        pts = np.asarray(points_fr, dtype=np.float64).reshape(-1, 2)
        rng_p = np.hypot(pts[:, 0], pts[:, 1])
        pts = pts[rng_p <= self.range_m]
        rng_p = rng_p[rng_p <= self.range_m]
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        cols = self.score.shape[1]
        hit = np.zeros(0, dtype=np.int64)  # this frame's cells (flat), never cleared by this frame
        if pts.size:
            ne = np.stack([position_ne[0] + pts[:, 0] * c - pts[:, 1] * s,
                           position_ne[1] + pts[:, 0] * s + pts[:, 1] * c], axis=1)
            r, col, inside = self.cell_of(ne)
            hit = np.unique(r[inside] * cols + col[inside])
        # seen through: scored cells in view, nearer than this frame's nearest point on their
        # bearing (and its two neighbours' bins) by more than a cell and a half
        live_r, live_c = np.nonzero(self.score > 0)
        if live_r.size:
            cn, ce = self.centre_of(live_r, live_c)
            dn, de = cn - position_ne[0], ce - position_ne[1]
            fwd, right = dn * c + de * s, -dn * s + de * c
            rng = np.hypot(fwd, right)
            brg = np.arctan2(right, fwd)
            nb = int(math.ceil(2 * view_half_rad / bin_rad)) + 1
            nearest = np.full(nb + 2, np.inf)
            if pts.size:
                b = np.clip(((np.arctan2(pts[:, 1], pts[:, 0]) + view_half_rad) / bin_rad).astype(np.int64), 0, nb - 1)
                np.minimum.at(nearest, b + 1, rng_p)
            near3 = np.minimum(np.minimum(nearest[:-2], nearest[1:-1]), nearest[2:])  # bin k and its neighbours
            in_view = (np.abs(brg) < view_half_rad - self.view_margin_rad) & (rng < self.range_m) & (rng > self.cell_m)
            kb = np.clip(((brg + view_half_rad) / bin_rad).astype(np.int64), 0, nb - 1)
            through = in_view & (near3[kb] > rng + 1.5 * self.cell_m) & ~np.isin(live_r * cols + live_c, hit)
            if through.any():
                rr, cc = live_r[through], live_c[through]
                self.score[rr, cc] = np.maximum(0.0, self.score[rr, cc] - self.clear)
        if hit.size:
            rr, cc = np.divmod(hit, cols)
            self.score[rr, cc] = np.minimum(self.hit_cap, self.score[rr, cc] + 1.0)

    # -- the plan ------------------------------------------------------------------------
    def costs(self) -> F64:
        """Per-cell traversal cost: inf within ``radius_m`` of an occupied cell, 1 + up to
        ``soft_cost`` within ``soft_m`` beyond, 1 elsewhere (unknown is free)."""
        occ = self.occupied()
        if not occ.any():
            return np.ones(self.score.shape)
        dist = cv2.distanceTransform(np.where(occ, 0, 1).astype(np.uint8), cv2.DIST_L2, 5).astype(np.float64)
        dist *= self.cell_m  # from the centre of the nearest occupied cell
        cost = 1.0 + self.soft_cost * np.clip(1.0 - (dist - self.radius_m) / max(self.soft_m, 1e-9), 0.0, 1.0)
        cost[dist < self.radius_m] = np.inf
        return np.asarray(cost, dtype=np.float64)

    def bearing(self, position_ne: tuple[float, float]) -> float | None:
        """The route's bearing (NED, rad) from ``position_ne``: toward the point ``lookahead_m``
        along the shortest path to the goal. None: no grid, outside it, or no path."""
        if self.origin_ne is None or self.goal_ne is None:
            return None
        occ = self.occupied()
        if not occ.any():
            self.last_path_ne = np.zeros((0, 2))
            return None  # nothing seen: the route is the goal's bearing
        cost = self.costs()
        gr, gc, g_in = self.cell_of(np.array([self.goal_ne]))
        vr, vc, v_in = self.cell_of(np.array([position_ne]))
        if not (g_in[0] and v_in[0]):
            return None
        goal_rc = (int(gr[0]), int(gc[0]))
        cost[goal_rc] = 1.0  # an obstacle at the goal does not hide the goal (the law still avoids it)
        start = self._nearest_passable(cost, int(vr[0]), int(vc[0]))
        if start is None:
            return None
        mcp = MCP_Geometric(cost, fully_connected=True)
        ctg, _ = mcp.find_costs([goal_rc], ends=[start])
        if not np.isfinite(ctg[start]):
            self.last_path_ne = np.zeros((0, 2))
            self._path_rc = np.zeros((0, 2), dtype=np.int64)
            return None
        path = np.asarray(mcp.traceback(start), dtype=np.int64)[::-1]  # vehicle ... goal
        kept = self._keep_previous(cost, start, float(ctg[start]))
        if kept is not None:
            path = kept
        self._path_rc = path
        pn, pe = self.centre_of(path[:, 0], path[:, 1])
        pts = np.stack([pn, pe], axis=1)
        pts[-1] = self.goal_ne
        self.last_path_ne = pts
        step = np.hypot(np.diff(pts[:, 0], prepend=position_ne[0]), np.diff(pts[:, 1], prepend=position_ne[1]))
        arc = np.cumsum(step)
        k = int(np.searchsorted(arc, self.lookahead_m))
        k = min(k, len(pts) - 1)
        # the farthest path point within the lookahead that a straight line from the vehicle
        # reaches without crossing a grown obstacle: through a gap, the line through the gap
        while k > 1 and not self._line_clear(cost, position_ne, (float(pts[k, 0]), float(pts[k, 1]))):
            k -= 1
        dn, de = pts[k, 0] - position_ne[0], pts[k, 1] - position_ne[1]
        if math.hypot(dn, de) < 1e-6:
            return None
        return math.atan2(de, dn)

    def _line_clear(self, cost: F64, a: tuple[float, float], b: tuple[float, float]) -> bool:
        """No grown obstacle on the segment a-b (NED), sampled every half cell; the first
        ``radius_m`` from ``a`` is not checked (the vehicle may stand in a grown zone)."""
        length = math.hypot(b[0] - a[0], b[1] - a[1])
        n = max(2, int(math.ceil(length / (0.5 * self.cell_m))) + 1)
        f = np.linspace(0.0, 1.0, n)
        f = f[f * length >= self.radius_m]
        if f.size == 0:
            return True
        ne = np.stack([a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])], axis=1)
        r, c, inside = self.cell_of(ne)
        return bool(np.isfinite(cost[r[inside], c[inside]]).all())

    def _keep_previous(self, cost: F64, start: tuple[int, int], new_cost: float) -> NDArray[np.int64] | None:
        """The previous path from its cell nearest the vehicle on, when it is still passable and
        costs at most ``switch_ratio`` × the new path's + ``switch_m``: a route does not flip to
        the other end of a wall each time a cell changes (that flies loops)."""
        prev = self._path_rc
        if prev.shape[0] < 2:
            return None
        d = np.hypot(prev[:, 0] - start[0], prev[:, 1] - start[1])
        k = int(np.argmin(d))
        if d[k] * self.cell_m > 1.5:
            return None
        rest = np.concatenate([np.array([start], dtype=np.int64), prev[k:]])
        c = cost[rest[:, 0], rest[:, 1]]
        if not np.isfinite(c[1:]).all():
            return None
        step = np.hypot(np.diff(rest[:, 0]), np.diff(rest[:, 1])) * 0.5 * (c[:-1] + c[1:])
        old_cost = float(np.sum(step))
        if old_cost <= self.switch_ratio * new_cost + self.switch_m / self.cell_m:
            return rest
        return None

    def _nearest_passable(self, cost: F64, r: int, c: int) -> tuple[int, int] | None:
        """The vehicle's cell, or (inside an obstacle's grown zone) the nearest passable cell
        within ``radius_m`` + a cell."""
        if np.isfinite(cost[r, c]):
            return (r, c)
        k = int(math.ceil(self.radius_m / self.cell_m)) + 1
        r0, r1 = max(0, r - k), min(cost.shape[0], r + k + 1)
        c0, c1 = max(0, c - k), min(cost.shape[1], c + k + 1)
        win = np.isfinite(cost[r0:r1, c0:c1])
        if not win.any():
            return None
        rr, cc = np.nonzero(win)
        d2 = (rr + r0 - r) ** 2 + (cc + c0 - c) ** 2
        o = np.lexsort((cc, rr, d2))[0]  # deterministic tie-break
        return (int(rr[o] + r0), int(cc[o] + c0))
