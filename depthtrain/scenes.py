"""The procedural styles of the depth data: their own PyBullet worlds, seen through vehicle/'s rig.

One of the two worlds depthtrain renders (depthtrain.harness_data is the other: vehicle/'s own
worlds, the ones the stack flies in); both render through depthtrain.render: vehicle/'s
``StereoRig`` at poses drawn by ``sample_poses``, sky marked invalid. What is procedural here is
data: each style's palettes, textures (bricks, stripes, checker, sand, ...), lighting and
shadows, obstacle families (spheres and lying capsules among them) and rig preset. The bodies
are PyBullet primitives (vehicle.scene's ``add_static_body``, textures through its
``load_texture``).

The rig is a preset of fixtures/vehicle/rigs (``sim`` or ``flight``) mounted as these sets were
made (:func:`procedural_rig`): both cameras at the body origin +- half a baseline (no mount
offset), near 0.1 m / far 40 m, PyBullet's own camera helpers (``camera_model="pybullet"``:
look-at view, FOV projection) and a style's light; a pixel whose depth-buffer value is at least
``SKY_BUFFER`` is sky. The shipped weights were trained on these sets
(fixtures/depthnet/MODEL_CARD.md, stage A) and docs/depth.md's seen / unseen columns are
measured on them, so a change of any of this changes data that ci/train_depth and
ci/eval_depth reproduce.

World styles (our analogue of KITTI = seen, vKITTI2 / DDAD / ApolloScape = unseen):

* seen:   ``forest`` (bark-textured cylinders, grass ground, high sun), ``urban`` (textured boxes,
  asphalt ground), both through the ``sim`` rig preset (hfov 82 deg, yaw +-15 deg, baseline
  0.10 m).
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
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
import pybullet as pb
from numpy.typing import NDArray

from depthtrain.errors import TrainConfigError
from depthtrain.render import Pose, sample_poses
from vehicle.config import validate_model
from vehicle.rig import (
    Lighting,
    RigPreset,
    StaticPose,
    StereoFrame,
    StereoRig,
    load_rig_preset,
    rotation_yaw_pitch,
)
from vehicle.scene import add_static_body, load_texture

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
#: a pixel whose depth-buffer value is at least this sees nothing (sky): depth 0
SKY_BUFFER = 0.99999


def procedural_rig(preset: str, width: int, height: int) -> StereoRig:
    """The rig preset ``preset`` of fixtures/vehicle/rigs as the procedural sets see through it:
    both cameras at the body origin, near ``NEAR_M`` / far ``FAR_M``, PyBullet's camera model."""
    pr = load_rig_preset(preset)
    pr = validate_model(RigPreset, {**pr.model_dump(), "name": f"{pr.name}_procedural",
                                    "mount_position_flu_m": (0.0, 0.0, 0.0), "near_m": NEAR_M, "far_m": FAR_M},
                        f"procedural rig {preset!r}", TrainConfigError)
    return StereoRig(pr, width, height, camera_model="pybullet")


@dataclass(frozen=True)
class StyleSpec:
    """A world style: obstacle families, colours, textures, light and the rig preset it is seen through."""

    obstacles: tuple[str, ...]
    palette: tuple[tuple[float, float, float], ...]
    texture: str
    ground_color: tuple[float, float, float]
    ground_texture: str
    light: Lighting
    rig: str = "sim"  # a preset of fixtures/vehicle/rigs (procedural_rig)
    density: tuple[int, int] = (25, 45)
    radius_m: tuple[float, float] = (0.15, 0.6)
    height_m: tuple[float, float] = (3.0, 9.0)


STYLES: dict[str, StyleSpec] = {
    "forest": StyleSpec(("cylinder",), ((0.45, 0.30, 0.18), (0.35, 0.25, 0.15), (0.25, 0.40, 0.20)),
                        "bark", (0.30, 0.50, 0.22), "grass",
                        Lighting((0.3, 0.4, 1.0), (1.0, 1.0, 0.95), 0.6, 0.5)),
    "urban": StyleSpec(("box",), ((0.6, 0.6, 0.62), (0.7, 0.55, 0.45), (0.45, 0.48, 0.55)),
                       "bricks", (0.32, 0.32, 0.34), "asphalt",
                       Lighting((-0.4, 0.3, 1.0), (1.0, 1.0, 1.0), 0.6, 0.5)),
    "unseen_texture": StyleSpec(("cylinder", "box"), ((0.2, 0.35, 0.7), (0.75, 0.2, 0.25),
                                                      (0.85, 0.75, 0.2)),
                                "stripes", (0.55, 0.45, 0.35), "checker",
                                Lighting((1.0, -0.2, 0.35), (1.0, 0.8, 0.6), 0.45, 0.6)),
    "unseen_objects": StyleSpec(("sphere", "wall", "capsule"), ((0.55, 0.5, 0.4), (0.3, 0.5, 0.5),
                                                                (0.6, 0.35, 0.5)),
                                "noise", (0.7, 0.62, 0.45), "sand",
                                Lighting((0.2, -0.8, 0.6), (0.9, 0.9, 1.0), 0.4, 0.5), rig="flight",
                                density=(20, 35)),
}


# a placeholder: each ``varied`` world draws its own spec (varied_spec)
STYLES["varied"] = STYLES["forest"]


def _hsv_rgb(h: float, s: float, v: float) -> tuple[float, float, float]:
    rgb = cv2.cvtColor(np.array([[[h * 179.0, s * 255.0, v * 255.0]]], np.float32).astype(np.uint8),
                       cv2.COLOR_HSV2RGB)[0, 0]
    return (float(rgb[0]) / 255.0, float(rgb[1]) / 255.0, float(rgb[2]) / 255.0)


def varied_spec(rng: np.random.Generator) -> StyleSpec:
    """One ``varied`` world's style: palette, textures, ground, light, radii (the sim rig)."""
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
        _VARIED_GROUNDS[int(rng.integers(len(_VARIED_GROUNDS)))],
        Lighting(light_dir, light_col, float(rng.uniform(0.3, 0.8)), float(rng.uniform(0.3, 0.7))),
        rig="sim",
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

    def render(self, rig: StereoRig, pose: Pose) -> StereoFrame:
        """Both cameras of ``rig`` with the body at ``pose``, in the style's light."""
        src = StaticPose(self.client, pose.position_enu_m, rotation_yaw_pitch(pose.yaw_rad, pose.pitch_rad))
        return rig.render(src, self.style_spec.light)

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
        return load_texture(cid, _texture(kind, rng, color), tdir / f"{style}_{seed}_{tag}.png")

    ground = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[80, 40, 0.05],
                                  rgbaColor=[1, 1, 1, 1], physicsClientId=cid)
    gcol = tuple(float(c) * rng.uniform(0.85, 1.15) for c in spec.ground_color)
    add_static_body(cid, ground, (30, 0, -0.05), texture=load_tex(spec.ground_texture, gcol, "g"))  # type: ignore[arg-type]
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
        col = spec.palette[int(rng.integers(len(spec.palette)))]
        tint = [float(np.clip(c * rng.uniform(0.8, 1.2), 0, 1)) for c in col]
        add_static_body(cid, vs, pos, quat, texs[int(rng.integers(len(texs)))], (*tint, 1.0))
        scene.footprint.append((x, y, foot))
    return scene


def flight_poses(scene: Scene, n: int, rng: np.random.Generator, clearance_m: float = 0.6) -> list[Pose]:
    """Poses along plausible flight paths: a few straight-ish legs through the field at 1-4 m
    altitude, heading wandering slowly, small pitch (forward flight), kept clear of obstacles."""
    foot = np.array(scene.footprint) if scene.footprint else np.zeros((0, 3))

    def propose(poses: Sequence[Pose]) -> Pose | None:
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
            return None
        return Pose(pos, yaw, float(rng.normal(0.08, 0.05)))

    return sample_poses(n, 50 * n, propose)
