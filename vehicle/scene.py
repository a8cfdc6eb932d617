"""Builds a :class:`~vehicle.worlds.World` into a PyBullet client: ground, textured obstacle meshes.

Visual meshes are generated here (with UVs in metres, so a texture tile covers the same area
on every obstacle); collision shapes are PyBullet primitives (plane, cylinder, box, capsule).
Textures are made with numpy from the world seed, written to a temporary directory only long
enough for ``p.loadTexture`` to read them.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pybullet as p
from numpy.typing import NDArray

from vehicle.errors import SimulationError
from vehicle.textures import make_texture
from vehicle.worlds import Obstacle, World

TEXTURE_TILE_M = {"bark": 1.0, "ground": 3.0, "wall": 2.0, "cloth": 1.0}
TEXTURE_VARIANTS = {"bark": 4, "ground": 1, "wall": 3, "cloth": 2}
CYLINDER_SEGMENTS = 16
GROUND_MARGIN_M = 60.0  # textured ground extends this far beyond the world bounds
GROUND_TILE_M = 10.0


@dataclass(frozen=True)
class Scene:
    ground_id: int
    obstacle_ids: tuple[int, ...]  # body id of world.obstacles[i]
    body_to_obstacle: dict[int, int]
    texture_ids: dict[str, tuple[int, ...]]


def _cylinder_mesh(r: float, h: float, tile: float) -> tuple[list[list[float]], list[int], list[list[float]], list[list[float]]]:
    n = CYLINDER_SEGMENTS
    v: list[list[float]] = []
    uv: list[list[float]] = []
    nr: list[list[float]] = []
    idx: list[int] = []
    circ = 2 * math.pi * r
    for j in range(n + 1):
        a = 2 * math.pi * j / n
        c, s = math.cos(a), math.sin(a)
        for z in (-h / 2, h / 2):
            v.append([r * c, r * s, z])
            uv.append([circ * j / n / tile, (z + h / 2) / tile])
            nr.append([c, s, 0.0])
    for j in range(n):
        b0, t0, b1, t1 = 2 * j, 2 * j + 1, 2 * j + 2, 2 * j + 3
        idx += [b0, b1, t1, b0, t1, t0]
    top = len(v)
    v.append([0.0, 0.0, h / 2])
    uv.append([0.0, 0.0])
    nr.append([0.0, 0.0, 1.0])
    for j in range(n + 1):
        a = 2 * math.pi * j / n
        v.append([r * math.cos(a), r * math.sin(a), h / 2])
        uv.append([r * math.cos(a) / tile, r * math.sin(a) / tile])
        nr.append([0.0, 0.0, 1.0])
    for j in range(n):
        idx += [top, top + 1 + j, top + 2 + j]
    return v, idx, uv, nr


def _box_mesh(sx: float, sy: float, sz: float, tile: float) -> tuple[list[list[float]], list[int], list[list[float]], list[list[float]]]:
    hx, hy, hz = sx / 2, sy / 2, sz / 2
    v: list[list[float]] = []
    uv: list[list[float]] = []
    nr: list[list[float]] = []
    idx: list[int] = []
    # (normal, u axis, v axis, half extents along normal/u/v)
    faces = [
        ((1, 0, 0), (0, 1, 0), (0, 0, 1), hx, hy, hz),
        ((-1, 0, 0), (0, -1, 0), (0, 0, 1), hx, hy, hz),
        ((0, 1, 0), (-1, 0, 0), (0, 0, 1), hy, hx, hz),
        ((0, -1, 0), (1, 0, 0), (0, 0, 1), hy, hx, hz),
        ((0, 0, 1), (1, 0, 0), (0, 1, 0), hz, hx, hy),
        ((0, 0, -1), (-1, 0, 0), (0, 1, 0), hz, hx, hy),
    ]
    for nrm, ua, va, hn, hu, hv in faces:
        base = len(v)
        n_, u_, w_ = np.array(nrm, float), np.array(ua, float), np.array(va, float)
        for su, sv in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
            pt = n_ * hn + u_ * hu * su + w_ * hv * sv
            v.append(pt.tolist())
            uv.append([(su + 1) * hu / tile, (sv + 1) * hv / tile])
            nr.append([float(c) for c in nrm])
        idx += [base, base + 1, base + 2, base, base + 2, base + 3]
    return v, idx, uv, nr


def _ground_mesh(world: World) -> tuple[list[list[float]], list[int], list[list[float]], list[list[float]]]:
    """The ground as a grid of GROUND_TILE_M squares (TinyRenderer is ~3x slower on one huge quad)."""
    (x0, y0), (x1, y1) = world.bounds_min_enu_m, world.bounds_max_enu_m
    m, s = GROUND_MARGIN_M, GROUND_TILE_M
    nx = int(math.ceil((x1 - x0 + 2 * m) / s))
    ny = int(math.ceil((y1 - y0 + 2 * m) / s))
    t = TEXTURE_TILE_M["ground"]
    v: list[list[float]] = []
    uv: list[list[float]] = []
    idx: list[int] = []
    for i in range(ny + 1):
        for j in range(nx + 1):
            x, y = x0 - m + j * s, y0 - m + i * s
            v.append([x, y, 0.0])
            uv.append([x / t, y / t])
    for i in range(ny):
        for j in range(nx):
            a = i * (nx + 1) + j
            idx += [a, a + 1, a + nx + 2, a, a + nx + 2, a + nx + 1]
    return v, idx, uv, [[0.0, 0.0, 1.0]] * len(v)


def load_texture(cid: int, rgb: NDArray[np.uint8], path: Path) -> int:
    """Write ``rgb`` (H×W×3) as a PNG at ``path`` and load it into client ``cid``: the texture id."""
    cv2.imwrite(str(path), rgb[:, :, ::-1])
    return int(p.loadTexture(str(path), physicsClientId=cid))


def add_static_body(cid: int, visual: int, position: Sequence[float] | NDArray[np.float64] = (0.0, 0.0, 0.0),
                    orientation: Sequence[float] = (0.0, 0.0, 0.0, 1.0), texture: int = -1,
                    rgba: Sequence[float] = (1.0, 1.0, 1.0, 1.0), collision: int = -1) -> int:
    """A massless (static) body of a visual shape, a texture and a colour (and a collision shape
    where given; ``texture`` -1: none) in client ``cid``: the body id."""
    body = p.createMultiBody(0, collision, visual, basePosition=list(position), baseOrientation=list(orientation),
                             physicsClientId=cid)
    p.changeVisualShape(body, -1, textureUniqueId=texture, rgbaColor=list(rgba), physicsClientId=cid)
    return int(body)


def _make_textures(cid: int, world: World) -> dict[str, tuple[int, ...]]:
    rng = np.random.default_rng([world.seed, 7919])
    low = world.texture == "low"
    out: dict[str, tuple[int, ...]] = {}
    with tempfile.TemporaryDirectory(prefix="vehicle-tex-") as tmp:
        for kind, count in TEXTURE_VARIANTS.items():
            ids = []
            for k in range(count):
                img = make_texture(kind, rng, 128, low_texture=low)  # type: ignore[arg-type]
                ids.append(load_texture(cid, img, Path(tmp) / f"{kind}{k}.png"))
            out[kind] = tuple(ids)
    return out


def _visual(cid: int, o: Obstacle) -> int:
    tile = TEXTURE_TILE_M.get(o.texture, 1.0)
    if o.kind == "cylinder":
        v, idx, uv, nr = _cylinder_mesh(o.radius_m, o.height_m, tile)
    elif o.kind == "box":
        v, idx, uv, nr = _box_mesh(*o.size_m, tile)
    else:
        return p.createVisualShape(p.GEOM_CAPSULE, radius=o.radius_m, length=max(o.height_m - 2 * o.radius_m, 1e-3),
                                   physicsClientId=cid)
    return p.createVisualShape(p.GEOM_MESH, vertices=v, indices=idx, uvs=uv, normals=nr, physicsClientId=cid)


def _collision(cid: int, o: Obstacle) -> int:
    if o.kind == "cylinder":
        return p.createCollisionShape(p.GEOM_CYLINDER, radius=o.radius_m, height=o.height_m, physicsClientId=cid)
    if o.kind == "box":
        return p.createCollisionShape(p.GEOM_BOX, halfExtents=[s / 2 for s in o.size_m], physicsClientId=cid)
    return p.createCollisionShape(p.GEOM_CAPSULE, radius=o.radius_m, height=max(o.height_m - 2 * o.radius_m, 1e-3),
                                  physicsClientId=cid)


def build_scene(cid: int, world: World) -> Scene:
    """Create the ground and every obstacle of ``world`` in client ``cid``."""
    try:
        tex = _make_textures(cid, world)
        gcol = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid)
        gv, gidx, guv, gnr = _ground_mesh(world)
        gvis = p.createVisualShape(p.GEOM_MESH, vertices=gv, indices=gidx, uvs=guv, normals=gnr,
                                   physicsClientId=cid)
        # The collision plane and the visual tiles are separate bodies: a body with a plane
        # collision shape makes TinyRenderer draw the plane too (~3x slower); the plane body gets a
        # hidden speck as its visual shape.
        hidden = p.createVisualShape(p.GEOM_SPHERE, radius=1e-4, physicsClientId=cid)
        ground = p.createMultiBody(0, gcol, hidden, basePosition=[0.0, 0.0, 0.0], physicsClientId=cid)
        add_static_body(cid, gvis, texture=tex["ground"][0])
        p.changeDynamics(ground, -1, lateralFriction=0.8, restitution=0.0, physicsClientId=cid)
        ids = []
        for i, o in enumerate(world.obstacles):
            q = p.getQuaternionFromEuler([0.0, 0.0, o.yaw_rad])
            col = _collision(cid, o)
            variants = tex[o.texture]
            ids.append(add_static_body(cid, _visual(cid, o), o.position_at(0), q, variants[i % len(variants)],
                                       collision=col))
    except p.error as err:
        raise SimulationError(f"cannot build world {world.name!r} in PyBullet: {err}") from err
    return Scene(ground, tuple(ids), {b: i for i, b in enumerate(ids)}, tex)
