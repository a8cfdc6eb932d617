"""Procedural PyBullet scenes rendered through a wide stereo rig: (RGB, z-depth) pairs.

The procedural half of the depth data; depthtrain.harness_data is the other half, rendered by
vehicle/ itself (its worlds and StereoRig: what the stack flies in). These styles are what
vehicle/ cannot render: their own palettes, textures (bricks, stripes, checker, sand, ...),
lighting and shadows, spheres and lying capsules, the 110 deg rig. The shipped weights were
trained on them (fixtures/depthnet/MODEL_CARD.md, stage A) and docs/depth.md's seen / unseen
columns are measured on them, so the output must stay as it is: a change here changes data
that ci/train_depth and ci/eval_depth reproduce. The camera model follows the rig conventions
of docs/interfaces.md (two cameras at the body origin +- half a baseline, yawed outward,
z-depth in metres, PyBullet's TinyRenderer) but is its own (``RigGeometry``: no mount offset,
PyBullet's FOV projection, near 0.1 m / far 40 m).

World styles (our analogue of KITTI = seen, vKITTI2 / DDAD / ApolloScape = unseen):

* seen:   ``forest`` (bark-textured cylinders, grass ground, high sun), ``urban`` (textured boxes,
  asphalt ground), both through the ``sim`` rig preset of fixtures/vehicle/rigs (hfov 82 deg,
  yaw +-15 deg, baseline 0.10 m).
* unseen: ``unseen_texture`` (the forest/urban obstacle families with new palettes and
  textures - stripes and checkers -, low warm light), ``unseen_objects`` (new obstacle families:
  spheres, thin walls, capsules on a sandy ground; dim light; through the ``flight`` rig preset:
  hfov 110 deg, yaw +-25 deg).
* training only: ``varied`` - the seen obstacle families (cylinders, boxes), each world drawing
  its own palette (random hues), obstacle texture (marble, spots, moss, rings, bark, bricks),
  ground pattern (gravel, dirt, tiles, grass, asphalt), light (direction, colour, ambient,
  diffuse), trunk radii (0.05-1.0 m), heights and density, through the sim rig (hfov 82 deg:
  a network that reads metric depth from one image must not see the FOV change).
  None of the unseen sets' textures (stripes, checker), grounds (checker, sand) or obstacle
  families (spheres, walls, capsules) and no 110 deg rig: training on it leaves the unseen
  columns unseen.

Everything is deterministic per (style, seed).
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
import pybullet as pb
from numpy.typing import NDArray

from depthtrain.errors import TrainConfigError

Style = Literal["forest", "urban", "unseen_texture", "unseen_objects", "varied"]
SEEN_STYLES: tuple[Style, ...] = ("forest", "urban")
UNSEEN_STYLES: tuple[Style, ...] = ("unseen_texture", "unseen_objects")
TRAIN_ONLY_STYLES: tuple[Style, ...] = ("varied",)
#: each style's stream of the world generator (fixed numbers: a new style must not shift the
#: existing styles' worlds, which the shipped weights and the test sets were made from)
_STYLE_STREAM = {"forest": 0, "unseen_objects": 1, "unseen_texture": 2, "urban": 3, "varied": 4}
_VARIED_TEXTURES = ("marble", "spots", "moss", "rings", "bark", "bricks")
_VARIED_GROUNDS = ("gravel", "dirt", "tiles", "grass", "asphalt")
NEAR_M = 0.1
FAR_M = 40.0


@dataclass(frozen=True)
class RigGeometry:
    """Wide stereo rig: two pinhole cameras yawed outward (left toward +y, FLU body frame)."""

    width: int = 160
    height: int = 120
    hfov_deg: float = 82.0
    yaw_deg: float = 15.0
    baseline_m: float = 0.10

    @property
    def vfov_deg(self) -> float:
        half = math.atan(math.tan(math.radians(self.hfov_deg) / 2) * self.height / self.width)
        return math.degrees(2 * half)


@dataclass(frozen=True)
class StyleSpec:
    obstacles: tuple[str, ...]
    palette: tuple[tuple[float, float, float], ...]
    texture: str
    ground_color: tuple[float, float, float]
    ground_texture: str
    light_dir: tuple[float, float, float]
    light_color: tuple[float, float, float]
    ambient: float
    diffuse: float
    hfov_deg: float = 82.0
    yaw_deg: float = 15.0
    density: tuple[int, int] = (25, 45)
    radius_m: tuple[float, float] = (0.15, 0.6)
    height_m: tuple[float, float] = (3.0, 9.0)


STYLES: dict[str, StyleSpec] = {
    "forest": StyleSpec(("cylinder",), ((0.45, 0.30, 0.18), (0.35, 0.25, 0.15), (0.25, 0.40, 0.20)),
                        "bark", (0.30, 0.50, 0.22), "grass", (0.3, 0.4, 1.0), (1.0, 1.0, 0.95),
                        0.6, 0.5),
    "urban": StyleSpec(("box",), ((0.6, 0.6, 0.62), (0.7, 0.55, 0.45), (0.45, 0.48, 0.55)),
                       "bricks", (0.32, 0.32, 0.34), "asphalt", (-0.4, 0.3, 1.0), (1.0, 1.0, 1.0),
                       0.6, 0.5),
    "unseen_texture": StyleSpec(("cylinder", "box"), ((0.2, 0.35, 0.7), (0.75, 0.2, 0.25),
                                                      (0.85, 0.75, 0.2)),
                                "stripes", (0.55, 0.45, 0.35), "checker", (1.0, -0.2, 0.35),
                                (1.0, 0.8, 0.6), 0.45, 0.6),
    "unseen_objects": StyleSpec(("sphere", "wall", "capsule"), ((0.55, 0.5, 0.4), (0.3, 0.5, 0.5),
                                                                (0.6, 0.35, 0.5)),
                                "noise", (0.7, 0.62, 0.45), "sand", (0.2, -0.8, 0.6),
                                (0.9, 0.9, 1.0), 0.4, 0.5, hfov_deg=110.0, yaw_deg=25.0,
                                density=(20, 35)),
}


# a placeholder: each ``varied`` world draws its own spec (varied_spec)
STYLES["varied"] = STYLES["forest"]


def _hsv_rgb(h: float, s: float, v: float) -> tuple[float, float, float]:
    rgb = cv2.cvtColor(np.array([[[h * 179.0, s * 255.0, v * 255.0]]], np.float32).astype(np.uint8),
                       cv2.COLOR_HSV2RGB)[0, 0]
    return (float(rgb[0]) / 255.0, float(rgb[1]) / 255.0, float(rgb[2]) / 255.0)


def varied_spec(rng: np.random.Generator) -> StyleSpec:
    """One ``varied`` world's style: palette, textures, ground, light, radii, rig FOV."""
    hue = rng.uniform(0, 1)
    palette = tuple(_hsv_rgb((hue + rng.uniform(-0.15, 0.15)) % 1.0, rng.uniform(0.1, 0.8),
                             rng.uniform(0.25, 0.9)) for _ in range(3))
    ground = _hsv_rgb(rng.uniform(0, 1), rng.uniform(0.05, 0.7), rng.uniform(0.2, 0.75))
    az, el = rng.uniform(-np.pi, np.pi), rng.uniform(0.25, 1.4)
    light_dir = (math.cos(az) * math.cos(el), math.sin(az) * math.cos(el), math.sin(el))
    warm = rng.uniform(-0.2, 0.2)
    light_col = (float(np.clip(1.0 + warm, 0, 1)), 0.95, float(np.clip(1.0 - warm, 0, 1)))
    r0 = rng.uniform(0.05, 0.4)
    lo = int(rng.integers(12, 35))
    return StyleSpec(
        ("cylinder", "box") if rng.random() < 0.4 else ("cylinder",), palette,
        _VARIED_TEXTURES[int(rng.integers(len(_VARIED_TEXTURES)))], ground,
        _VARIED_GROUNDS[int(rng.integers(len(_VARIED_GROUNDS)))], light_dir, light_col,
        float(rng.uniform(0.3, 0.8)), float(rng.uniform(0.3, 0.7)),
        hfov_deg=82.0, yaw_deg=15.0,
        density=(lo, lo + int(rng.integers(5, 30))), radius_m=(r0, r0 + rng.uniform(0.05, 0.6)),
        height_m=(float(rng.uniform(1.5, 4.0)), float(rng.uniform(5.0, 10.0))))


_Pattern = Callable[[NDArray[np.float32], NDArray[np.float32], NDArray[np.float32], NDArray[np.float32], int],
                    NDArray[np.float32]]


def _bricks(xx: NDArray[np.float32], yy: NDArray[np.float32], low: NDArray[np.float32],
            fine: NDArray[np.float32], size: int) -> NDArray[np.float32]:
    row = (yy // 16).astype(int)
    mortar = ((yy % 16) < 2) | (((xx + 16 * (row % 2)) % 32) < 2)
    return np.where(mortar, 0.5, 0.05 * low + 0.05 * fine).astype(np.float32)


def _noise_pattern(amp: float) -> _Pattern:
    return lambda xx, yy, low, fine, size: amp * low + amp * 0.8 * fine


#: pattern (relative brightness) of each texture kind from the pixel grid, a low-frequency and a
#: per-pixel noise field; every kind draws the same random fields first, so a kind's pattern
#: does not depend on the others
_PATTERNS: dict[str, _Pattern] = {
    "bark": lambda xx, yy, low, fine, size: 0.25 * np.sin(xx / size * 2 * np.pi * 6 + 2 * low) + 0.08 * fine,
    "bricks": _bricks,
    "stripes": lambda xx, yy, low, fine, size: 0.35 * np.sign(np.sin((xx + yy) / size * 2 * np.pi * 5)) + 0.05 * fine,
    "checker": lambda xx, yy, low, fine, size: 0.3 * (((xx // 16) + (yy // 16)) % 2 * 2 - 1) + 0.05 * fine,
    "grass": _noise_pattern(0.3), "sand": _noise_pattern(0.12), "asphalt": _noise_pattern(0.08),
    "noise": _noise_pattern(0.25),
    # training-only kinds (the ``varied`` style)
    "marble": lambda xx, yy, low, fine, size: 0.3 * np.sin((xx + 3 * yy) / size * 2 * np.pi * 2 + 4 * low) + 0.04 * fine,
    "spots": lambda xx, yy, low, fine, size: 0.4 * (low > 0.6) - 0.3 * (low < -0.8) + 0.06 * fine,
    "moss": lambda xx, yy, low, fine, size: 0.35 * np.tanh(2 * low) + 0.15 * fine,
    "rings": lambda xx, yy, low, fine, size: 0.25 * np.sin(
        np.hypot(xx - size / 2, yy - size / 2) / size * 2 * np.pi * 4 + low) + 0.05 * fine,
    "gravel": lambda xx, yy, low, fine, size: 0.45 * fine + 0.1 * low,
    "dirt": lambda xx, yy, low, fine, size: 0.25 * low + 0.3 * cv2.GaussianBlur(fine, (5, 5), 1.5),
    "tiles": lambda xx, yy, low, fine, size: np.where(((yy % 32) < 2) | ((xx % 32) < 2), -0.5,
                                                      0.08 * low + 0.05 * fine),
}


def _texture(kind: str, rng: np.random.Generator, color: tuple[float, float, float],
             size: int = 128) -> NDArray[np.uint8]:
    """Procedural RGB texture around ``color``."""
    base = np.array(color, dtype=np.float32)
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32)
    noise = rng.normal(0, 1, (size // 8, size // 8)).astype(np.float32)
    low = np.asarray(cv2.resize(noise, (size, size), interpolation=cv2.INTER_CUBIC), dtype=np.float32)
    fine = rng.normal(0, 1, (size, size)).astype(np.float32)
    if kind not in _PATTERNS:
        raise TrainConfigError(f"unknown texture kind {kind!r}")
    pat = _PATTERNS[kind](xx, yy, low, fine, size)
    img = base[None, None, :] * (1.0 + pat[..., None])
    return (np.clip(img, 0, 1) * 255).astype(np.uint8)


@dataclass
class Scene:
    """One PyBullet world (own DIRECT client) of a style; obstacles as (x, y, radius) discs."""

    style: str
    seed: int
    client: int
    footprint: list[tuple[float, float, float]] = field(default_factory=list)
    spec: StyleSpec | None = None  # the style drawn for this world (None: STYLES[style])

    @property
    def style_spec(self) -> StyleSpec:
        return self.spec if self.spec is not None else STYLES[self.style]

    def close(self) -> None:
        if self.client >= 0:
            pb.disconnect(physicsClientId=self.client)
            self.client = -1


def build_scene(style: str, seed: int, tex_dir: Path | None = None) -> Scene:
    """Obstacle field of ``style`` in x in [3, 60], y in [-15, 15], ground at z = 0."""
    if style not in STYLES:
        raise TrainConfigError(f"unknown world style {style!r}; expected one of {sorted(STYLES)}")
    rng = np.random.default_rng([seed, _STYLE_STREAM[style]])
    spec = varied_spec(rng) if style == "varied" else STYLES[style]
    cid = pb.connect(pb.DIRECT)
    scene = Scene(style, seed, cid, spec=spec if style == "varied" else None)
    tdir = Path(tex_dir or tempfile.mkdtemp(prefix="depthtex_"))
    tdir.mkdir(parents=True, exist_ok=True)

    def load_tex(kind: str, color: tuple[float, float, float], tag: str) -> int:
        path = tdir / f"{style}_{seed}_{tag}.png"
        cv2.imwrite(str(path), cv2.cvtColor(_texture(kind, rng, color), cv2.COLOR_RGB2BGR))
        return int(pb.loadTexture(str(path), physicsClientId=cid))

    ground = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[80, 40, 0.05],
                                  rgbaColor=[1, 1, 1, 1], physicsClientId=cid)
    gid = pb.createMultiBody(0, -1, ground, basePosition=[30, 0, -0.05], physicsClientId=cid)
    gcol = tuple(float(c) * rng.uniform(0.85, 1.15) for c in spec.ground_color)
    pb.changeVisualShape(gid, -1, textureUniqueId=load_tex(spec.ground_texture, gcol, "g"),  # type: ignore[arg-type]
                         physicsClientId=cid)
    texs = [load_tex(spec.texture, spec.palette[i % len(spec.palette)], f"o{i}") for i in range(4)]
    n = int(rng.integers(spec.density[0], spec.density[1] + 1))
    for _ in range(n):
        kind = spec.obstacles[int(rng.integers(len(spec.obstacles)))]
        x, y = float(rng.uniform(3, 60)), float(rng.uniform(-15, 15))
        yaw = float(rng.uniform(-np.pi, np.pi))
        quat = pb.getQuaternionFromEuler([0, 0, yaw])
        if kind == "cylinder":
            r, h = float(rng.uniform(*spec.radius_m)), float(rng.uniform(*spec.height_m))
            vs = pb.createVisualShape(pb.GEOM_CYLINDER, radius=r, length=h, physicsClientId=cid)
            pos, foot = [x, y, h / 2], r
        elif kind == "box":
            hx, hy, hz = rng.uniform(0.3, 2.5), rng.uniform(0.3, 2.5), rng.uniform(1.0, 6.0)
            vs = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[hx, hy, hz], physicsClientId=cid)
            pos, foot = [x, y, float(hz)], float(math.hypot(hx, hy))
        elif kind == "sphere":
            r = float(rng.uniform(0.4, 1.8))
            z = float(rng.choice([r, rng.uniform(1.0, 4.0)]))
            vs = pb.createVisualShape(pb.GEOM_SPHERE, radius=r, physicsClientId=cid)
            pos, foot = [x, y, z], r
        elif kind == "wall":
            hx, hy, hz = rng.uniform(1.5, 4.0), 0.1, rng.uniform(1.0, 3.0)
            vs = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[hx, hy, hz], physicsClientId=cid)
            pos, foot = [x, y, float(hz)], float(hx)
        else:  # capsule, lying or standing
            r, h = float(rng.uniform(0.2, 0.5)), float(rng.uniform(1.0, 4.0))
            vs = pb.createVisualShape(pb.GEOM_CAPSULE, radius=r, length=h, physicsClientId=cid)
            if rng.random() < 0.5:
                quat = pb.getQuaternionFromEuler([np.pi / 2, 0, yaw])
                pos, foot = [x, y, r + float(rng.uniform(0, 2))], h / 2 + r
            else:
                pos, foot = [x, y, h / 2 + r], r
        bid = pb.createMultiBody(0, -1, vs, basePosition=pos, baseOrientation=quat,
                                 physicsClientId=cid)
        col = spec.palette[int(rng.integers(len(spec.palette)))]
        tint = [float(np.clip(c * rng.uniform(0.8, 1.2), 0, 1)) for c in col]
        pb.changeVisualShape(bid, -1, textureUniqueId=texs[int(rng.integers(len(texs)))],
                             rgbaColor=[*tint, 1.0], physicsClientId=cid)
        scene.footprint.append((x, y, foot))
    return scene


def _rot_z(a: float) -> NDArray[np.float64]:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def render_rig(
    scene: Scene,
    position_enu_m: NDArray[np.float64],
    yaw_rad: float,
    pitch_rad: float,
    rig: RigGeometry,
) -> list[tuple[NDArray[np.uint8], NDArray[np.float32]]]:
    """[(rgb, z-depth)] of the left (id 0) and right (id 1) cameras; depth 0 beyond FAR_M."""
    spec = scene.style_spec
    out: list[tuple[NDArray[np.uint8], NDArray[np.float32]]] = []
    proj = pb.computeProjectionMatrixFOV(rig.vfov_deg, rig.width / rig.height, NEAR_M, FAR_M)
    # the rig is rigid: body attitude = yaw then pitch (positive pitch = nose down, about
    # body y), cameras yawed +-yaw_deg inside the body frame
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    body = _rot_z(yaw_rad) @ np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    up = body @ np.array([0.0, 0.0, 1.0])
    for side in (1.0, -1.0):  # left camera yawed toward +y, right toward -y
        cam_yaw = side * math.radians(rig.yaw_deg)
        fwd_b = np.array([math.cos(cam_yaw), math.sin(cam_yaw), 0.0])
        eye = position_enu_m + body @ np.array([0.0, side * rig.baseline_m / 2, 0.0])
        fwd = body @ fwd_b
        view = pb.computeViewMatrix(eye.tolist(), (eye + fwd).tolist(), up.tolist())
        _, _, rgba, zbuf, _ = pb.getCameraImage(
            rig.width, rig.height, view, proj, renderer=pb.ER_TINY_RENDERER,
            lightDirection=list(spec.light_dir), lightColor=list(spec.light_color),
            lightAmbientCoeff=spec.ambient, lightDiffuseCoeff=spec.diffuse, shadow=1,
            physicsClientId=scene.client)
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(rig.height, rig.width, 4)[..., :3]
        zb = np.asarray(zbuf, dtype=np.float64).reshape(rig.height, rig.width)
        z = FAR_M * NEAR_M / (FAR_M - (FAR_M - NEAR_M) * zb)
        depth = np.where(zb < 0.99999, z, 0.0).astype(np.float32)
        depth[depth >= FAR_M * 0.999] = 0.0
        out.append((np.ascontiguousarray(rgb), depth))
    return out


def flight_poses(
    scene: Scene, n: int, rng: np.random.Generator, clearance_m: float = 0.6
) -> list[tuple[NDArray[np.float64], float, float]]:
    """Poses along plausible flight paths: a few straight-ish legs through the field at 1-4 m
    altitude, heading wandering slowly, small pitch (forward flight), kept clear of obstacles."""
    poses: list[tuple[NDArray[np.float64], float, float]] = []
    foot = np.array(scene.footprint) if scene.footprint else np.zeros((0, 3))
    tries = 0
    while len(poses) < n and tries < 50 * n:
        tries += 1
        if not poses or rng.random() < 0.15:  # start a new leg
            pos = np.array([rng.uniform(-2, 20), rng.uniform(-8, 8), rng.uniform(1.0, 4.0)])
            yaw = float(rng.normal(0, 0.5))
        else:
            prev, yaw, _ = poses[-1]
            yaw = float(yaw + rng.normal(0, 0.15))
            step = rng.uniform(0.8, 2.5)
            pos = prev + np.array([math.cos(yaw) * step, math.sin(yaw) * step,
                                   rng.normal(0, 0.15)])
            pos[2] = float(np.clip(pos[2], 0.8, 4.5))
        if len(foot) and np.min(np.hypot(foot[:, 0] - pos[0], foot[:, 1] - pos[1]) - foot[:, 2]) \
                < clearance_m:
            continue
        pitch = float(rng.normal(0.08, 0.05))
        poses.append((pos, yaw, pitch))
    return poses
