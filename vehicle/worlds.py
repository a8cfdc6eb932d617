"""Seeded obstacle worlds: specs (YAML/dict, validated), generators, and the World description.

Generators (``WorldSpec.generator.kind``): ``open``, ``forest`` (textured cylinders: density in
trees per 100 m², minimum spacing between trunk surfaces, uniform radius and height ranges),
``boxes`` (boxes and square pillars), ``walls`` (walls across the start→goal axis, each with
gaps: a narrow passage), ``obstacles3d`` (horizontal beams at flight height on two posts,
overhanging slabs on one post, over a sparse forest), ``moving`` (person-sized capsules walking
back and forth across the start→goal line, over a sparse forest).

Conventions and choices:

* The world is the rectangle ``size_m`` centred on the origin (ENU). Start and goal are on the
  ground (z = 0), by default 2 m inside the west and east edges on y = 0.
* Nothing is placed within ``keepout_radius_m`` (horizontal, to the obstacle surface) of the
  start or the goal; moving obstacles' whole paths respect this too.
* ``passable_clearance_m`` (None = no guarantee): the generator retries with derived seeds
  (``default_rng([seed, attempt])``) until a planar path at ``flight_altitude_m`` exists whose
  distance to every *static* obstacle reaching the band altitude ± clearance is at least the
  clearance (grid EDT + connectivity, see :mod:`vehicle.geometry`); after ``max_attempts`` it
  raises :class:`WorldError`. Moving obstacles are not part of this check.
* Density is honoured exactly up to rounding: ``round(density * area / 100)`` obstacles, or a
  :class:`WorldError` if they cannot be placed with the spacing.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import Field, field_validator, model_validator

from vehicle.config import StrictModel, load_yaml_model, validate_model
from vehicle.errors import WorldError
from vehicle.geometry import is_passable, plan_path

F64 = NDArray[np.float64]
NS_PER_S = 1_000_000_000
Vec3 = tuple[float, float, float]

# --------------------------------------------------------------------------------------------
# Specs


class OpenParams(StrictModel):
    kind: Literal["open"] = "open"


class ForestParams(StrictModel):
    kind: Literal["forest"] = "forest"
    density_per_100m2: float = Field(default=8.0, ge=0)
    min_spacing_m: float = Field(default=1.2, ge=0)  # between trunk surfaces
    radius_min_m: float = Field(default=0.15, gt=0)
    radius_max_m: float = Field(default=0.35, gt=0)
    height_min_m: float = Field(default=5.0, gt=0)
    height_max_m: float = Field(default=9.0, gt=0)

    @model_validator(mode="after")
    def _ranges(self) -> ForestParams:
        if self.radius_max_m < self.radius_min_m or self.height_max_m < self.height_min_m:
            raise ValueError("radius/height ranges: max must be >= min")
        return self


class BoxesParams(StrictModel):
    kind: Literal["boxes"] = "boxes"
    density_per_100m2: float = Field(default=4.0, ge=0)
    min_spacing_m: float = Field(default=1.2, ge=0)  # between bounding circles
    size_min_m: float = Field(default=0.6, gt=0)
    size_max_m: float = Field(default=2.0, gt=0)
    height_min_m: float = Field(default=1.0, gt=0)
    height_max_m: float = Field(default=4.0, gt=0)
    pillar_fraction: float = Field(default=0.4, ge=0, le=1)
    pillar_size_m: float = Field(default=0.4, gt=0)
    pillar_height_m: float = Field(default=6.0, gt=0)


class WallsParams(StrictModel):
    kind: Literal["walls"] = "walls"
    n_walls: int = Field(default=2, ge=1)
    gaps_per_wall: int = Field(default=1, ge=1)
    gap_width_m: float = Field(default=1.6, gt=0)
    thickness_m: float = Field(default=0.3, gt=0)
    height_m: float = Field(default=3.5, gt=0)
    length_m: float | None = Field(default=None, gt=0)  # None: span the world's width


class Obstacles3dParams(StrictModel):
    kind: Literal["obstacles3d"] = "obstacles3d"
    n_beams: int = Field(default=4, ge=0)
    beam_length_min_m: float = Field(default=3.0, gt=0)
    beam_length_max_m: float = Field(default=6.0, gt=0)
    beam_thickness_m: float = Field(default=0.25, gt=0)
    n_overhangs: int = Field(default=2, ge=0)
    overhang_size_m: float = Field(default=3.0, gt=0)
    overhang_thickness_m: float = Field(default=0.5, gt=0)
    background_density_per_100m2: float = Field(default=2.0, ge=0)
    corridor_half_width_m: float = Field(default=3.0, gt=0)  # 3-D obstacles sit near the start→goal line


class MovingParams(StrictModel):
    kind: Literal["moving"] = "moving"
    n_people: int = Field(default=3, ge=0)
    person_radius_m: float = Field(default=0.25, gt=0)
    person_height_m: float = Field(default=1.8, gt=0)
    speed_min_mps: float = Field(default=1.0, ge=0)
    speed_max_mps: float = Field(default=1.5, ge=0)
    path_length_m: float = Field(default=10.0, gt=0)
    background_density_per_100m2: float = Field(default=2.0, ge=0)


GeneratorParams = Annotated[
    OpenParams | ForestParams | BoxesParams | WallsParams | Obstacles3dParams | MovingParams,
    Field(discriminator="kind"),
]


class WorldSpec(StrictModel):
    """What world to generate. ``generator`` may be given as a name (``"forest"``) or a mapping."""

    name: str = "world"
    size_m: tuple[float, float] = (25.0, 25.0)
    generator: GeneratorParams = ForestParams()
    seed: int = 0
    texture: Literal["textured", "low"] = "textured"
    passable_clearance_m: float | None = Field(default=0.6, gt=0)
    flight_altitude_m: float = Field(default=1.5, gt=0)
    start_xy_m: tuple[float, float] | None = None
    goal_xy_m: tuple[float, float] | None = None
    keepout_radius_m: float = Field(default=2.0, ge=0)
    edge_margin_m: float = Field(default=2.0, ge=0)
    max_attempts: int = Field(default=50, ge=1)
    passability_resolution_m: float = Field(default=0.1, gt=0)

    @field_validator("generator", mode="before")
    @classmethod
    def _name_to_mapping(cls, v: Any) -> Any:
        return {"kind": v} if isinstance(v, str) else v

    @model_validator(mode="after")
    def _check(self) -> WorldSpec:
        if min(self.size_m) <= 2 * self.edge_margin_m:
            raise ValueError("size_m must exceed twice edge_margin_m")
        return self

    @property
    def bounds_min_m(self) -> tuple[float, float]:
        return (-self.size_m[0] / 2, -self.size_m[1] / 2)

    @property
    def bounds_max_m(self) -> tuple[float, float]:
        return (self.size_m[0] / 2, self.size_m[1] / 2)

    def start_goal_xy(self) -> tuple[tuple[float, float], tuple[float, float]]:
        sx = self.start_xy_m or (-self.size_m[0] / 2 + self.edge_margin_m, 0.0)
        gx = self.goal_xy_m or (self.size_m[0] / 2 - self.edge_margin_m, 0.0)
        return (float(sx[0]), float(sx[1])), (float(gx[0]), float(gx[1]))

    @staticmethod
    def from_yaml(path: str | Path) -> WorldSpec:
        return load_yaml_model(WorldSpec, path)

    @staticmethod
    def from_dict(data: dict[str, Any], source: str = "world spec") -> WorldSpec:
        return validate_model(WorldSpec, data, source)


#: Named presets. ``forest_25`` / ``forest_100``: the paper's 25 × 25 m and 100 × 100 m forests
#: (the paper gives no density; 8 and 3 trees per 100 m² are our choice).
WORLD_PRESETS: dict[str, dict[str, Any]] = {
    "open": {"name": "open", "generator": {"kind": "open"}},
    "forest_25": {"name": "forest_25", "size_m": (25.0, 25.0), "generator": {"kind": "forest", "density_per_100m2": 8.0}},
    "forest_100": {
        "name": "forest_100", "size_m": (100.0, 100.0),
        "generator": {"kind": "forest", "density_per_100m2": 3.0}, "passability_resolution_m": 0.2,
    },
    "boxes": {"name": "boxes", "generator": {"kind": "boxes"}},
    "walls": {"name": "walls", "generator": {"kind": "walls"}},
    "walls_low_texture": {"name": "walls_low_texture", "generator": {"kind": "walls"}, "texture": "low"},
    "obstacles3d": {"name": "obstacles3d", "generator": {"kind": "obstacles3d"}},
    "moving": {"name": "moving", "generator": {"kind": "moving"}},
}
DEFAULT_WORLD = "forest_25"


def world_preset(name: str, **overrides: Any) -> WorldSpec:
    """A named preset (see :data:`WORLD_PRESETS`), with top-level keys overridden."""
    if name not in WORLD_PRESETS:
        raise WorldError(f"unknown world preset {name!r}; known: {sorted(WORLD_PRESETS)}")
    return validate_model(WorldSpec, {**WORLD_PRESETS[name], **overrides}, f"world preset {name}")


# --------------------------------------------------------------------------------------------
# The world


@dataclass(frozen=True)
class Motion:
    """Back-and-forth walk along a polyline at constant speed (positions of the obstacle centre)."""

    waypoints_enu_m: tuple[Vec3, ...]
    speed_mps: float
    phase_m: float = 0.0  # distance along the path at t = 0

    def position_at(self, time_ns: int) -> F64:
        w = np.asarray(self.waypoints_enu_m, dtype=float)
        seg = np.linalg.norm(np.diff(w, axis=0), axis=1)
        length = float(seg.sum())
        if length == 0.0:
            return w[0].copy()
        s = (self.phase_m + self.speed_mps * time_ns / NS_PER_S) % (2 * length)
        if s > length:
            s = 2 * length - s
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        k = int(np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1))
        f = (s - cum[k]) / seg[k] if seg[k] > 0 else 0.0
        return w[k] + f * (w[k + 1] - w[k])


@dataclass(frozen=True)
class Obstacle:
    """One obstacle. ``position_enu_m`` is the centre (at t = 0 for moving ones).

    kind ``cylinder``: vertical, radius ``size_m[0] / 2``, height ``size_m[2]``;
    ``box``: full extents ``size_m`` in its own frame, yawed by ``yaw_rad`` about z;
    ``capsule``: vertical, radius ``size_m[0] / 2``, total height ``size_m[2]``.
    ``role`` says what it stands for (tree, box, pillar, wall, beam, post, overhang, person).
    """

    kind: Literal["cylinder", "box", "capsule"]
    position_enu_m: Vec3
    size_m: Vec3
    role: str
    yaw_rad: float = 0.0
    texture: str = "bark"
    motion: Motion | None = None

    @property
    def radius_m(self) -> float:
        return self.size_m[0] / 2

    @property
    def height_m(self) -> float:
        return self.size_m[2]

    @property
    def footprint_radius_m(self) -> float:
        """Radius of the horizontal circle that contains the footprint."""
        return self.radius_m if self.kind != "box" else 0.5 * math.hypot(self.size_m[0], self.size_m[1])

    def position_at(self, time_ns: int) -> F64:
        if self.motion is None:
            return np.asarray(self.position_enu_m, dtype=float)
        return self.motion.position_at(time_ns)

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "kind": self.kind, "role": self.role, "position_enu_m": list(self.position_enu_m),
            "size_m": list(self.size_m), "yaw_rad": self.yaw_rad, "texture": self.texture,
        }
        if self.kind in ("cylinder", "capsule"):
            d["radius_m"] = self.radius_m
        d["height_m"] = self.height_m
        if self.motion is not None:
            d["motion"] = {
                "waypoints_enu_m": [list(w) for w in self.motion.waypoints_enu_m],
                "speed_mps": self.motion.speed_mps, "phase_m": self.motion.phase_m, "mode": "back_and_forth",
            }
        return d


@dataclass(frozen=True)
class World:
    """A generated world: obstacles, start/goal (ENU, m), bounds, and a digest."""

    spec: WorldSpec
    seed: int
    obstacles: tuple[Obstacle, ...]
    start_enu_m: Vec3
    goal_enu_m: Vec3
    bounds_min_enu_m: tuple[float, float]
    bounds_max_enu_m: tuple[float, float]
    attempt: int = 0  # which derived seed produced it (passability retries)
    _digest: str = field(default="", compare=False)

    @staticmethod
    def custom(
        obstacles: tuple[Obstacle, ...] | list[Obstacle], size_m: tuple[float, float] = (25.0, 25.0),
        start_xy_m: tuple[float, float] | None = None, goal_xy_m: tuple[float, float] | None = None,
        name: str = "custom", texture: Literal["textured", "low"] = "textured", seed: int = 0,
    ) -> World:
        """A hand-made world (tests, scenarios): exactly these obstacles, no generator, no checks."""
        spec = WorldSpec(name=name, size_m=size_m, generator=OpenParams(), seed=seed, texture=texture,
                         passable_clearance_m=None, start_xy_m=start_xy_m, goal_xy_m=goal_xy_m)
        (sx, sy), (gx, gy) = spec.start_goal_xy()
        return World(spec, seed, tuple(obstacles), (sx, sy, 0.0), (gx, gy, 0.0), spec.bounds_min_m, spec.bounds_max_m)

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def texture(self) -> str:
        return self.spec.texture

    @property
    def flight_altitude_m(self) -> float:
        return self.spec.flight_altitude_m

    @property
    def moving_obstacles(self) -> tuple[int, ...]:
        return tuple(i for i, o in enumerate(self.obstacles) if o.motion is not None)

    def to_dict(self) -> dict[str, Any]:
        return {
            "spec": self.spec.model_dump(mode="json"),
            "seed": self.seed,
            "attempt": self.attempt,
            "start_enu_m": list(self.start_enu_m),
            "goal_enu_m": list(self.goal_enu_m),
            "bounds_min_enu_m": list(self.bounds_min_enu_m),
            "bounds_max_enu_m": list(self.bounds_max_enu_m),
            "obstacles": [o.to_dict() for o in self.obstacles],
        }

    def digest(self) -> str:
        """sha256 of the canonical JSON of :meth:`to_dict` (same seed and spec -> same digest)."""
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()

    def obstacle_positions_at(self, time_ns: int) -> F64:
        return np.array([o.position_at(time_ns) for o in self.obstacles]).reshape(-1, 3)

    def density_per_100m2(self, role: str | None = None) -> float:
        n = sum(1 for o in self.obstacles if role is None or o.role == role)
        return 100.0 * n / (self.spec.size_m[0] * self.spec.size_m[1])

    def is_passable(self, clearance_m: float, resolution_m: float | None = None) -> bool:
        return is_passable(
            self.obstacles, self.bounds_min_enu_m, self.bounds_max_enu_m, self.start_enu_m[:2],
            self.goal_enu_m[:2], self.flight_altitude_m, clearance_m,
            resolution_m or self.spec.passability_resolution_m,
        )

    def free_path(self, clearance_m: float, resolution_m: float | None = None) -> F64 | None:
        """A planar path (N×2) start→goal keeping ``clearance_m`` from static obstacles, or None."""
        return plan_path(
            self.obstacles, self.bounds_min_enu_m, self.bounds_max_enu_m, self.start_enu_m[:2],
            self.goal_enu_m[:2], self.flight_altitude_m, clearance_m,
            resolution_m or self.spec.passability_resolution_m,
        )


# --------------------------------------------------------------------------------------------
# Generators


class _Placer:
    """Rejection sampling of footprint circles with spacing and start/goal keep-outs."""

    def __init__(self, spec: WorldSpec, rng: np.random.Generator) -> None:
        self.spec = spec
        self.rng = rng
        self.xy: list[tuple[float, float]] = []
        self.r: list[float] = []
        s, g = spec.start_goal_xy()
        self.keep = np.array([s, g])

    def free(self, x: float, y: float, r: float, spacing: float, keep_r: float | None = None) -> bool:
        bmin, bmax = self.spec.bounds_min_m, self.spec.bounds_max_m
        kr = r if keep_r is None else keep_r
        if not (bmin[0] + kr <= x <= bmax[0] - kr and bmin[1] + kr <= y <= bmax[1] - kr):
            return False
        if np.any(np.hypot(self.keep[:, 0] - x, self.keep[:, 1] - y) < self.spec.keepout_radius_m + kr):
            return False
        if self.xy:
            a = np.asarray(self.xy)
            d = np.hypot(a[:, 0] - x, a[:, 1] - y) - np.asarray(self.r) - r
            if np.any(d < spacing):
                return False
        return True

    def add(self, x: float, y: float, r: float) -> None:
        self.xy.append((x, y))
        self.r.append(r)

    def place(self, r: float, spacing: float, tries: int = 2000,
              region: tuple[tuple[float, float], tuple[float, float]] | None = None,
              keep_r: float | None = None) -> tuple[float, float] | None:
        """Centre of a footprint circle of radius ``r`` (``keep_r``: radius for bounds and keep-outs)."""
        lo, hi = region or (self.spec.bounds_min_m, self.spec.bounds_max_m)
        for _ in range(tries):
            x = float(self.rng.uniform(lo[0], hi[0]))
            y = float(self.rng.uniform(lo[1], hi[1]))
            if self.free(x, y, r, spacing, keep_r):
                self.add(x, y, r)
                return x, y
        return None


def _count(density: float, spec: WorldSpec) -> int:
    return int(round(density * spec.size_m[0] * spec.size_m[1] / 100.0))


def _forest(pl: _Placer, n: int, fp: ForestParams) -> list[Obstacle]:
    out = []
    for k in range(n):
        r = float(pl.rng.uniform(fp.radius_min_m, fp.radius_max_m))
        h = float(pl.rng.uniform(fp.height_min_m, fp.height_max_m))
        xy = pl.place(r, fp.min_spacing_m)
        if xy is None:
            raise WorldError(
                f"forest: placed only {k} of {n} trees (density_per_100m2={fp.density_per_100m2}, "
                f"min_spacing_m={fp.min_spacing_m}, radius up to {fp.radius_max_m} m): lower the density or spacing"
            )
        out.append(Obstacle("cylinder", (xy[0], xy[1], h / 2), (2 * r, 2 * r, h), "tree", texture="bark"))
    return out


def _gen_open(spec: WorldSpec, pl: _Placer) -> list[Obstacle]:
    return []


def _gen_forest(spec: WorldSpec, pl: _Placer) -> list[Obstacle]:
    fp = spec.generator
    assert isinstance(fp, ForestParams)
    return _forest(pl, _count(fp.density_per_100m2, spec), fp)


def _gen_boxes(spec: WorldSpec, pl: _Placer) -> list[Obstacle]:
    bp = spec.generator
    assert isinstance(bp, BoxesParams)
    n = _count(bp.density_per_100m2, spec)
    out = []
    for k in range(n):
        pillar = bool(pl.rng.random() < bp.pillar_fraction)
        if pillar:
            sx = sy = bp.pillar_size_m
            h = bp.pillar_height_m
        else:
            sx, sy = (float(v) for v in pl.rng.uniform(bp.size_min_m, bp.size_max_m, 2))
            h = float(pl.rng.uniform(bp.height_min_m, bp.height_max_m))
        yaw = float(pl.rng.uniform(-math.pi, math.pi))
        xy = pl.place(0.5 * math.hypot(sx, sy), bp.min_spacing_m)
        if xy is None:
            raise WorldError(f"boxes: placed only {k} of {n} (density_per_100m2={bp.density_per_100m2})")
        out.append(Obstacle("box", (xy[0], xy[1], h / 2), (sx, sy, h), "pillar" if pillar else "box",
                            yaw_rad=yaw, texture="wall"))
    return out


def _gen_walls(spec: WorldSpec, pl: _Placer) -> list[Obstacle]:
    wp = spec.generator
    assert isinstance(wp, WallsParams)
    (sx, _), (gx, _) = spec.start_goal_xy()
    lo = sx + spec.keepout_radius_m + wp.thickness_m
    hi = gx - spec.keepout_radius_m - wp.thickness_m
    if hi <= lo:
        raise WorldError("walls: no room between the start and goal keep-outs")
    xs = np.linspace(lo, hi, wp.n_walls + 2)[1:-1] if wp.n_walls > 1 else np.array([(lo + hi) / 2])
    ymin, ymax = spec.bounds_min_m[1], spec.bounds_max_m[1]
    if wp.length_m is not None:
        ymin, ymax = max(ymin, -wp.length_m / 2), min(ymax, wp.length_m / 2)
    out = []
    for x in xs:
        gaps: list[float] = []
        for _ in range(200):
            if len(gaps) == wp.gaps_per_wall:
                break
            c = float(pl.rng.uniform(ymin + wp.gap_width_m, ymax - wp.gap_width_m))
            if all(abs(c - g) > 2 * wp.gap_width_m for g in gaps):
                gaps.append(c)
        if len(gaps) < wp.gaps_per_wall:
            raise WorldError(f"walls: cannot fit {wp.gaps_per_wall} gaps of {wp.gap_width_m} m")
        edges = [ymin] + [e for g in sorted(gaps) for e in (g - wp.gap_width_m / 2, g + wp.gap_width_m / 2)] + [ymax]
        for a, b in zip(edges[::2], edges[1::2], strict=True):
            if b - a > 1e-3:
                out.append(Obstacle("box", (float(x), (a + b) / 2, wp.height_m / 2),
                                    (wp.thickness_m, b - a, wp.height_m), "wall", texture="wall"))
    return out


def _gen_obstacles3d(spec: WorldSpec, pl: _Placer) -> list[Obstacle]:
    op = spec.generator
    assert isinstance(op, Obstacles3dParams)
    (sx, _), (gx, _) = spec.start_goal_xy()
    alt = spec.flight_altitude_m
    region = ((sx + spec.keepout_radius_m + 1, -op.corridor_half_width_m),
              (gx - spec.keepout_radius_m - 1, op.corridor_half_width_m))
    out: list[Obstacle] = []
    post_r = 0.08
    for k in range(op.n_beams):
        length = float(pl.rng.uniform(op.beam_length_min_m, op.beam_length_max_m))
        yaw = float(math.pi / 2 + pl.rng.uniform(-0.5, 0.5))  # roughly across the flight line
        z = float(alt + pl.rng.uniform(-0.3, 0.3))
        # Beams are thin: a smaller circle than length/2 lets them sit side by side (no crossing).
        xy = pl.place(length / 3, 0.0, region=region, keep_r=length / 2 + 2 * post_r)
        if xy is None:
            raise WorldError(f"obstacles3d: cannot place beam {k}")
        t = op.beam_thickness_m
        out.append(Obstacle("box", (xy[0], xy[1], z), (length, t, t), "beam", yaw_rad=yaw, texture="bark"))
        for sgn in (-1.0, 1.0):
            px = xy[0] + sgn * (length / 2 + post_r) * math.cos(yaw)
            py = xy[1] + sgn * (length / 2 + post_r) * math.sin(yaw)
            top = z + t / 2
            out.append(Obstacle("cylinder", (px, py, top / 2), (2 * post_r, 2 * post_r, top), "post", texture="bark"))
    for k in range(op.n_overhangs):
        s = op.overhang_size_m
        bottom = float(alt - 0.2 + pl.rng.uniform(-0.3, 0.3))
        yaw = float(pl.rng.uniform(-math.pi, math.pi))
        xy = pl.place(0.5 * s, 0.5, region=region, keep_r=0.5 * math.hypot(s, s))
        if xy is None:
            raise WorldError(f"obstacles3d: cannot place overhang {k}")
        th = op.overhang_thickness_m
        out.append(Obstacle("box", (xy[0], xy[1], bottom + th / 2), (s, s, th), "overhang", yaw_rad=yaw,
                            texture="wall"))
        # One post under a corner: the slab overhangs the free space beside it.
        cx = xy[0] + 0.4 * s * math.cos(yaw) - 0.4 * s * math.sin(yaw)
        cy = xy[1] + 0.4 * s * math.sin(yaw) + 0.4 * s * math.cos(yaw)
        out.append(Obstacle("cylinder", (cx, cy, bottom / 2), (0.2, 0.2, bottom), "post", texture="bark"))
    bg = ForestParams(density_per_100m2=op.background_density_per_100m2)
    out += _forest(pl, _count(bg.density_per_100m2, spec), bg)
    return out


def _gen_moving(spec: WorldSpec, pl: _Placer) -> list[Obstacle]:
    mp = spec.generator
    assert isinstance(mp, MovingParams)
    (sx, _), (gx, _) = spec.start_goal_xy()
    bg = ForestParams(density_per_100m2=mp.background_density_per_100m2)
    out = _forest(pl, _count(bg.density_per_100m2, spec), bg)
    lo = sx + spec.keepout_radius_m + mp.person_radius_m + 0.5
    hi = gx - spec.keepout_radius_m - mp.person_radius_m - 0.5
    half = min(mp.path_length_m / 2, spec.size_m[1] / 2 - mp.person_radius_m - 0.1)
    r, h = mp.person_radius_m, mp.person_height_m
    for _ in range(mp.n_people):
        x = float(pl.rng.uniform(lo, hi))
        speed = float(pl.rng.uniform(mp.speed_min_mps, mp.speed_max_mps))
        phase = float(pl.rng.uniform(0.0, 4 * half))
        a, b = (x, -half, h / 2), (x, half, h / 2)
        m = Motion((a, b), speed, phase)
        out.append(Obstacle("capsule", tuple(float(v) for v in m.position_at(0)), (2 * r, 2 * r, h),  # type: ignore[arg-type]
                            "person", texture="cloth", motion=m))
    return out


_GENERATORS: dict[str, Callable[[WorldSpec, _Placer], list[Obstacle]]] = {
    "open": _gen_open,
    "forest": _gen_forest,
    "boxes": _gen_boxes,
    "walls": _gen_walls,
    "obstacles3d": _gen_obstacles3d,
    "moving": _gen_moving,
}


def generate_world(spec: WorldSpec | str, seed: int | None = None) -> World:
    """Generate a world from a spec (or a preset name); ``seed`` overrides ``spec.seed``."""
    if isinstance(spec, str):
        spec = world_preset(spec)
    seed = spec.seed if seed is None else int(seed)
    if seed != spec.seed:
        spec = spec.model_copy(update={"seed": seed})
    (sx, sy), (gx, gy) = spec.start_goal_xy()
    bmin, bmax = spec.bounds_min_m, spec.bounds_max_m
    for pt, what in (((sx, sy), "start"), ((gx, gy), "goal")):
        if not (bmin[0] <= pt[0] <= bmax[0] and bmin[1] <= pt[1] <= bmax[1]):
            raise WorldError(f"{what} {pt} is outside the world bounds {bmin}..{bmax}")
    gen = _GENERATORS[spec.generator.kind]
    why = "not passable"
    for attempt in range(spec.max_attempts):
        rng = np.random.default_rng([seed, attempt])
        try:
            obstacles = tuple(gen(spec, _Placer(spec, rng)))
        except WorldError as err:  # placement failed with this draw: retry with the next derived seed
            why = str(err)
            continue
        world = World(spec, seed, obstacles, (sx, sy, 0.0), (gx, gy, 0.0), bmin, bmax, attempt)
        if spec.passable_clearance_m is None or world.is_passable(spec.passable_clearance_m):
            return world
        why = f"no passable field with clearance {spec.passable_clearance_m} m"
    raise WorldError(
        f"world {spec.name!r} ({spec.generator.kind}, seed {seed}) failed {spec.max_attempts} attempts; "
        f"last: {why}; lower the density or the clearance"
    )
