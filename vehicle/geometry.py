"""Analytic geometry of obstacles: signed distances, footprints, passability and free paths.

Obstacle kinds (see :class:`vehicle.worlds.Obstacle`): vertical cylinders, boxes yawed about z,
vertical capsules. Distances are to the obstacle surface, negative inside.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

if TYPE_CHECKING:
    from vehicle.worlds import Obstacle

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class ShapeArrays:
    """Obstacles packed by kind for vectorised distance queries (positions at one time)."""

    cyl_c: F64  # (Nc, 3) centres
    cyl_r: F64  # (Nc,)
    cyl_hh: F64  # (Nc,) half heights
    box_c: F64  # (Nb, 3)
    box_h: F64  # (Nb, 3) half extents in the box frame
    box_cos: F64  # (Nb,)
    box_sin: F64
    cap_c: F64  # (Nk, 3)
    cap_r: F64
    cap_hs: F64  # half length of the axis segment
    cyl_idx: NDArray[np.int64]  # index into the world's obstacle tuple
    box_idx: NDArray[np.int64]
    cap_idx: NDArray[np.int64]

    @staticmethod
    def from_obstacles(obstacles: Sequence[Obstacle], time_ns: int = 0) -> ShapeArrays:
        cyl = [(i, o) for i, o in enumerate(obstacles) if o.kind == "cylinder"]
        box = [(i, o) for i, o in enumerate(obstacles) if o.kind == "box"]
        cap = [(i, o) for i, o in enumerate(obstacles) if o.kind == "capsule"]

        def arr(rows: list[list[float]], w: int) -> F64:
            return np.asarray(rows, dtype=float).reshape(-1, w)

        return ShapeArrays(
            cyl_c=arr([list(o.position_at(time_ns)) for _, o in cyl], 3),
            cyl_r=np.array([o.radius_m for _, o in cyl], dtype=float),
            cyl_hh=np.array([o.height_m / 2 for _, o in cyl], dtype=float),
            box_c=arr([list(o.position_at(time_ns)) for _, o in box], 3),
            box_h=arr([[s / 2 for s in o.size_m] for _, o in box], 3),
            box_cos=np.cos(np.array([o.yaw_rad for _, o in box], dtype=float)),
            box_sin=np.sin(np.array([o.yaw_rad for _, o in box], dtype=float)),
            cap_c=arr([list(o.position_at(time_ns)) for _, o in cap], 3),
            cap_r=np.array([o.radius_m for _, o in cap], dtype=float),
            cap_hs=np.array([max(o.height_m / 2 - o.radius_m, 0.0) for _, o in cap], dtype=float),
            cyl_idx=np.array([i for i, _ in cyl], dtype=np.int64),
            box_idx=np.array([i for i, _ in box], dtype=np.int64),
            cap_idx=np.array([i for i, _ in cap], dtype=np.int64),
        )

    def with_capsules_at(self, centres: F64) -> ShapeArrays:
        return ShapeArrays(**{**self.__dict__, "cap_c": centres})

    def distances(self, point: ArrayLike) -> tuple[F64, NDArray[np.int64]]:
        """Signed surface distance from one point to every obstacle, and the obstacle indices."""
        q = np.asarray(point, dtype=float)
        out = []
        if len(self.cyl_r):
            d = self.cyl_c - q
            dxy = np.hypot(d[:, 0], d[:, 1]) - self.cyl_r
            dz = np.abs(d[:, 2]) - self.cyl_hh
            outside = np.hypot(np.maximum(dxy, 0), np.maximum(dz, 0))
            out.append(outside + np.minimum(np.maximum(dxy, dz), 0.0))
        if len(self.box_c):
            d = q - self.box_c
            lx = self.box_cos * d[:, 0] + self.box_sin * d[:, 1]
            ly = -self.box_sin * d[:, 0] + self.box_cos * d[:, 1]
            qq = np.abs(np.stack([lx, ly, d[:, 2]], axis=1)) - self.box_h
            outside = np.linalg.norm(np.maximum(qq, 0.0), axis=1)
            out.append(outside + np.minimum(qq.max(axis=1), 0.0))
        if len(self.cap_r):
            d = q - self.cap_c
            dz = np.clip(d[:, 2], -self.cap_hs, self.cap_hs)
            seg = d.copy()
            seg[:, 2] -= dz
            out.append(np.linalg.norm(seg, axis=1) - self.cap_r)
        if not out:
            return np.zeros(0), np.zeros(0, dtype=np.int64)
        return np.concatenate(out), np.concatenate([self.cyl_idx, self.box_idx, self.cap_idx])


def signed_distance(obstacles: Sequence[Obstacle], points: ArrayLike, time_ns: int = 0) -> F64:
    """Min signed distance from each of N points (N×3) to any obstacle (inf when there are none)."""
    shapes = ShapeArrays.from_obstacles(obstacles, time_ns)
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    res = np.full(len(pts), np.inf)
    for k, q in enumerate(pts):
        d, _ = shapes.distances(q)
        if len(d):
            res[k] = d.min()
    return res


@dataclass(frozen=True)
class Grid:
    """A 2-D grid over the world's bounds (cell (i, j) centre at x0 + (j + .5) res, y0 + (i + .5) res)."""

    x0: float
    y0: float
    res: float
    nx: int
    ny: int

    @staticmethod
    def over(bmin: Sequence[float], bmax: Sequence[float], res: float) -> Grid:
        nx = int(np.ceil((bmax[0] - bmin[0]) / res))
        ny = int(np.ceil((bmax[1] - bmin[1]) / res))
        return Grid(float(bmin[0]), float(bmin[1]), res, nx, ny)

    def cell(self, xy: Sequence[float]) -> tuple[int, int]:
        j = int(np.clip((xy[0] - self.x0) / self.res, 0, self.nx - 1))
        i = int(np.clip((xy[1] - self.y0) / self.res, 0, self.ny - 1))
        return i, j

    def centre(self, i: F64, j: F64) -> tuple[F64, F64]:
        return self.x0 + (j + 0.5) * self.res, self.y0 + (i + 0.5) * self.res


def footprint_occupancy(obstacles: Sequence[Obstacle], grid: Grid, z_lo: float, z_hi: float) -> NDArray[np.bool_]:
    """Cells covered by the footprint of static obstacles that reach into the band [z_lo, z_hi]."""
    occ = np.zeros((grid.ny, grid.nx), dtype=bool)
    for o in obstacles:
        if o.motion is not None:
            continue
        c = o.position_enu_m
        if c[2] + o.height_m / 2 < z_lo or c[2] - o.height_m / 2 > z_hi:
            continue
        ext = 0.5 * float(np.hypot(o.size_m[0], o.size_m[1])) + grid.res
        j0 = max(int((c[0] - ext - grid.x0) / grid.res), 0)
        j1 = min(int((c[0] + ext - grid.x0) / grid.res) + 1, grid.nx)
        i0 = max(int((c[1] - ext - grid.y0) / grid.res), 0)
        i1 = min(int((c[1] + ext - grid.y0) / grid.res) + 1, grid.ny)
        if j0 >= j1 or i0 >= i1:
            continue
        ii, jj = np.mgrid[i0:i1, j0:j1]
        x, y = grid.centre(ii.astype(float), jj.astype(float))
        dx, dy = x - c[0], y - c[1]
        if o.kind == "box":
            cs, sn = np.cos(o.yaw_rad), np.sin(o.yaw_rad)
            lx, ly = cs * dx + sn * dy, -sn * dx + cs * dy
            inside = (np.abs(lx) <= o.size_m[0] / 2) & (np.abs(ly) <= o.size_m[1] / 2)
        else:
            inside = dx * dx + dy * dy <= o.radius_m**2
        occ[i0:i1, j0:j1] |= inside
    return occ


def clearance_map(obstacles: Sequence[Obstacle], grid: Grid, z_lo: float, z_hi: float) -> F64:
    """Distance (m) from each cell centre to the nearest occupied footprint cell (EDT)."""
    occ = footprint_occupancy(obstacles, grid, z_lo, z_hi)
    if not occ.any():
        return np.full(occ.shape, np.inf)
    return np.asarray(ndimage.distance_transform_edt(~occ), dtype=float) * grid.res


def free_mask(obstacles: Sequence[Obstacle], grid: Grid, altitude_m: float, clearance_m: float) -> NDArray[np.bool_]:
    """Cells whose centre is at least ``clearance_m`` from every static obstacle at ``altitude_m``.

    Obstacles count if they reach into [altitude - clearance, altitude + clearance]; a cell's
    EDT value is reduced conservatively by 1.5 cells: the surface point nearest a free cell may
    lie in a cell whose centre is outside the obstacle, so the nearest occupied centre can be
    up to a cell diagonal farther than the surface (a property test found the 0.7-cell margin
    too small).
    """
    cm = clearance_map(obstacles, grid, altitude_m - clearance_m, altitude_m + clearance_m)
    return cm - grid.res * 1.5 >= clearance_m


def is_passable(
    obstacles: Sequence[Obstacle], bmin: Sequence[float], bmax: Sequence[float], start_xy: Sequence[float],
    goal_xy: Sequence[float], altitude_m: float, clearance_m: float, resolution_m: float = 0.1,
) -> bool:
    """Whether a planar path at ``altitude_m`` with ``clearance_m`` to every static obstacle joins start and goal."""
    grid = Grid.over(bmin, bmax, resolution_m)
    free = free_mask(obstacles, grid, altitude_m, clearance_m)
    s, g = grid.cell(start_xy), grid.cell(goal_xy)
    if not (free[s] and free[g]):
        return False
    labels, _ = ndimage.label(free, structure=np.ones((3, 3)))
    return bool(labels[s] == labels[g])


def plan_path(
    obstacles: Sequence[Obstacle], bmin: Sequence[float], bmax: Sequence[float], start_xy: Sequence[float],
    goal_xy: Sequence[float], altitude_m: float, clearance_m: float, resolution_m: float = 0.1,
) -> F64 | None:
    """Shortest grid path (N×2, metres) through cells with the given clearance, or None."""
    from skimage.graph import route_through_array

    grid = Grid.over(bmin, bmax, resolution_m)
    free = free_mask(obstacles, grid, altitude_m, clearance_m)
    s, g = grid.cell(start_xy), grid.cell(goal_xy)
    if not (free[s] and free[g]):
        return None
    cm = clearance_map(obstacles, grid, altitude_m - clearance_m, altitude_m + clearance_m)
    # Unit cost in free space, slightly cheaper far from obstacles; blocked cells prohibitive.
    cost = np.where(free, 1.0 + 1.0 / (1.0 + np.minimum(cm, 10.0)), 1e9)
    path, total = route_through_array(cost, s, g, fully_connected=True, geometric=True)
    idx = np.asarray(path, dtype=float)
    if not free[idx[:, 0].astype(int), idx[:, 1].astype(int)].all():
        return None
    x, y = grid.centre(idx[:, 0], idx[:, 1])
    pts = np.stack([x, y], axis=1)
    pts[0], pts[-1] = start_xy, goal_xy
    return pts
