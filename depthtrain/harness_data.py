"""(RGB, depth) pairs rendered by the harness's own vehicle/ package (worlds + StereoRig).

The deployment distribution: the worlds the HIL scenarios fly in (``vehicle.worlds`` presets)
seen through ``sim.rig`` (the ``sim`` preset: hfov 82 deg, yaw +-15 deg, baseline 0.10 m) exactly
as a flight sees them. The other generator, depthtrain.scenes, renders its own procedural
worlds; both go through depthtrain.render (poses by ``sample_poses``, captures by
``frame_images``). The vehicle is placed kinematically (``Simulation.reset_pose``) at poses
along the start->goal line at flight altitude with lateral wander and small pitch
(:func:`harness_poses`), skipping poses closer than 0.5 m to an obstacle. Sky pixels (depth at
or beyond 0.999 ``far_m``) are marked invalid (0).

Splits (world seeds are disjoint, so no test world is ever trained on):

* test (``HARNESS_WORLDS`` x ``HARNESS_TEST_SEEDS``): the harness test set of docs/depth.md;
* train / val (``HARNESS_TRAIN_WORLDS`` x seeds from ``HARNESS_TRAIN_SEED0`` /
  ``HARNESS_VAL_SEED0``): the fine-tuning data. The train presets include the four test presets
  (new seeds) plus ``forest_100`` and a dense forest variant (``forest_25_dense``);
* unseen (``HARNESS_UNSEEN_WORLDS`` x ``HARNESS_UNSEEN_SEEDS``): presets never trained on
  (low-texture walls, moving obstacles at t = 0), to measure generalisation to new harness
  styles after the fine-tuning.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pybullet as pb

from depthtrain.data import DepthSet, DepthSetBuilder
from depthtrain.errors import DatasetError
from depthtrain.render import Pose, frame_images, sample_poses, sky_limit_m

HARNESS_WORLDS: tuple[str, ...] = ("forest_25", "boxes", "walls", "obstacles3d")
HARNESS_TEST_SEEDS: tuple[int, ...] = tuple(range(50_000, 50_008))
HARNESS_TRAIN_WORLDS: tuple[str, ...] = (
    "forest_25", "forest_25_dense", "forest_100", "boxes", "walls", "obstacles3d")
HARNESS_TRAIN_SEED0 = 60_000
HARNESS_VAL_SEED0 = 70_000
HARNESS_UNSEEN_WORLDS: tuple[str, ...] = ("walls_low_texture", "moving")
HARNESS_UNSEEN_SEEDS: tuple[int, ...] = tuple(range(80_000, 80_008))
#: first world seed of the training views through the paper's ``flight`` rig (110 deg x 2),
#: ``--harness-flight-worlds``: after the ``sim``-rig training seeds, before the validation ones
HARNESS_FLIGHT_SEED0 = 65_000
#: first world seed of the training-only people worlds (``--harness-people``), after the
#: flight-rig seeds, before the validation ones
HARNESS_PEOPLE_SEED0 = 67_000
#: training-only worlds with people (person-sized capsules among trees, seen at t = 0): the
#: network had never seen a person and read them 1.3-1.5x too far at 4-6 m (docs/stack.md,
#: moving obstacles). Their people wear the bark and wall textures, never the moving preset's
#: cloth, and their radii and heights differ from it, so that preset stays an unseen look.
HARNESS_PEOPLE_WORLDS: tuple[str, ...] = ("people_bark", "people_wall")
#: first world seed of the training-only close-up worlds (``--harness-close``), after the people
#: seeds, before the validation ones
HARNESS_CLOSE_SEED0 = 68_000
#: presets whose big flat surfaces the close-up views look at from 0.6-3 m (:func:`close_poses`):
#: the shipped network read beams 2.9x and overhanging slabs 2.5x too far within 3 m, trees 0.97x
#: (docs/depth.md, "Depth by object"), and obstacle_3d's collisions are slabs, beams and posts
HARNESS_CLOSE_WORLDS: tuple[str, ...] = ("obstacles3d", "boxes", "walls")
#: the obstacle roles a close-up view is aimed at (any role where a preset has none of these)
CLOSE_ROLES: tuple[str, ...] = ("beam", "overhang", "post", "box", "wall")
#: first world seed of the training-only trunk close-up worlds (``--harness-trunks``), after the
#: close-up seeds, before the validation ones
HARNESS_TRUNK_SEED0 = 69_000
#: forests whose trunks the trunk close-ups look at from 0.3-1.5 m of the bark, anywhere across
#: both cameras (:func:`trunk_poses`): in forest_dense the vehicle is hit by trunks 0.4-1 m away
#: near the view's edges, which every set of weights read 1.5-2x too far (docs/stack.md,
#: nineteenth session); the line poses never come nearer than 0.5 m
HARNESS_TRUNK_WORLDS: tuple[str, ...] = ("forest_25_dense", "forest_25_thick", "forest_25_thin")

#: more varied training presets (``--harness-varied``): trunk radii from 6 cm to 0.8 m, denser
#: and bigger boxes, more walls with more gaps (all with the vehicle's textures; never the
#: low-texture walls or the moving people of the unseen presets)
HARNESS_VARIED_WORLDS: tuple[str, ...] = (
    "forest_25", "forest_25_dense", "forest_25_thin", "forest_25_thick", "forest_100", "boxes",
    "boxes_dense", "walls", "walls_many", "obstacles3d")

# Variants of vehicle presets used only for training data (name -> preset, top-level overrides).
_VARIANTS: dict[str, tuple[str, dict[str, object]]] = {
    "forest_25_dense": ("forest_25", {"generator": {"kind": "forest", "density_per_100m2": 14.0}}),
    "forest_25_thin": ("forest_25", {"generator": {"kind": "forest", "density_per_100m2": 12.0,
                                                   "radius_min_m": 0.06, "radius_max_m": 0.18,
                                                   "min_spacing_m": 1.0}}),
    "forest_25_thick": ("forest_25", {"generator": {"kind": "forest", "density_per_100m2": 5.0,
                                                    "radius_min_m": 0.35, "radius_max_m": 0.8,
                                                    "height_min_m": 3.0}}),
    "boxes_dense": ("boxes", {"generator": {"kind": "boxes", "density_per_100m2": 5.5, "size_min_m": 0.4,
                                            "size_max_m": 2.5, "height_max_m": 6.0}}),
    "walls_many": ("walls", {"generator": {"kind": "walls", "n_walls": 3, "gaps_per_wall": 2,
                                           "gap_width_m": 2.0}}),
    "people_bark": ("moving", {"generator": {"kind": "moving", "n_people": 8, "person_radius_m": 0.22,
                                             "person_height_m": 1.7, "background_density_per_100m2": 3.0}}),
    "people_wall": ("moving", {"generator": {"kind": "moving", "n_people": 8, "person_radius_m": 0.3,
                                             "person_height_m": 1.9, "background_density_per_100m2": 4.0}}),
}
#: the people's texture in a variant (the generator dresses them in the moving preset's cloth)
_PERSON_TEXTURE: dict[str, str] = {"people_bark": "bark", "people_wall": "wall"}


def harness_world(name: str, seed: int) -> object:
    """A vehicle/ world of a preset (or one of the training variants above) and seed."""
    from vehicle.worlds import generate_world, world_preset

    if name in _VARIANTS:
        base, over = _VARIANTS[name]
        world = generate_world(world_preset(base, **over), seed)
        tex = _PERSON_TEXTURE.get(name)
        if tex is not None:
            world = dataclasses.replace(world, obstacles=tuple(
                dataclasses.replace(o, texture=tex) if o.role == "person" else o for o in world.obstacles))
        return world
    return generate_world(name, seed)


def harness_train_seeds(n_worlds: int, seed0: int = HARNESS_TRAIN_SEED0) -> list[int]:
    """World seeds of a train / val split; disjoint from the test and unseen seeds."""
    seeds = list(range(seed0, seed0 + n_worlds))
    clash = set(seeds) & (set(HARNESS_TEST_SEEDS) | set(HARNESS_UNSEEN_SEEDS))
    if clash:
        raise DatasetError(f"harness train/val seeds {sorted(clash)} overlap the test seeds")
    if seed0 < HARNESS_VAL_SEED0 and seed0 + n_worlds > HARNESS_VAL_SEED0:
        raise DatasetError(f"harness train seeds {seed0}..{seed0 + n_worlds - 1} run into the "
                           f"validation seeds ({HARNESS_VAL_SEED0}+)")
    return seeds


def _place(sim: Any, pose: Pose) -> None:
    sim.reset_pose(pose.position_enu_m, pb.getQuaternionFromEuler([0.0, pose.pitch_rad, pose.yaw_rad]))


def harness_poses(sim: Any, world: Any, n: int, rng: np.random.Generator, clearance_m: float = 0.5) -> list[Pose]:
    """Poses along the start->goal line (up to 80 % of it) at flight altitude, with lateral
    wander, heading noise and small pitch; a pose closer than ``clearance_m`` to an obstacle is
    refused (``sim.min_clearance_m`` with the vehicle placed there)."""
    start = np.asarray(world.start_enu_m, dtype=float)
    axis = np.asarray(world.goal_enu_m, dtype=float) - start
    heading = math.atan2(axis[1], axis[0])

    def propose(_poses: Sequence[Pose]) -> Pose | None:
        pos = start + rng.uniform(0.0, 0.8) * axis
        pos[:2] += rng.normal(0, 2.0) * np.array([-math.sin(heading), math.cos(heading)])
        pos[2] = world.spec.flight_altitude_m + rng.normal(0, 0.3)
        pose = Pose(pos, heading + rng.normal(0, 0.4), rng.normal(0.06, 0.04))
        _place(sim, pose)
        return None if sim.min_clearance_m() < clearance_m else pose

    return sample_poses(n, 40 * n, propose)


def close_poses(sim: Any, world: Any, n: int, rng: np.random.Generator, clearance_m: float = 0.35,
                range_m: tuple[float, float] = (0.6, 3.0), roles: Sequence[str] = CLOSE_ROLES,
                heading_spread_rad: float = 0.6) -> list[Pose]:
    """Close-up poses: each looks at a random obstacle (of ``roles`` where the world has any)
    from ``range_m`` of its centre's nearest point on its footprint, at flight altitude with
    noise, the heading at it within ±``heading_spread_rad`` (0.6: it lands in either camera and
    across the overlap), small pitch; a pose nearer than ``clearance_m`` to any obstacle is
    refused."""
    obs = [o for o in world.obstacles if o.role in roles] or list(world.obstacles)
    if not obs:
        return harness_poses(sim, world, n, rng)

    def propose(_poses: Sequence[Pose]) -> Pose | None:
        o = obs[int(rng.integers(len(obs)))]
        cx, cy = float(o.position_enu_m[0]), float(o.position_enu_m[1])
        # a point of the obstacle's footprint: along its long side for boxes, the centre otherwise
        if o.kind == "box":
            u = float(rng.uniform(-0.5, 0.5))
            along = o.size_m[0] if o.size_m[0] >= o.size_m[1] else o.size_m[1]
            ang = o.yaw_rad if o.size_m[0] >= o.size_m[1] else o.yaw_rad + math.pi / 2
            cx, cy = cx + u * along * math.cos(ang), cy + u * along * math.sin(ang)
            half = 0.5 * min(o.size_m[0], o.size_m[1])
        else:
            half = 0.5 * o.size_m[0]
        bearing = float(rng.uniform(-math.pi, math.pi))
        dist = half + float(rng.uniform(*range_m))
        pos = np.array([cx - dist * math.cos(bearing), cy - dist * math.sin(bearing),
                        world.spec.flight_altitude_m + rng.normal(0, 0.3)])
        pose = Pose(pos, bearing + float(rng.uniform(-heading_spread_rad, heading_spread_rad)),
                    float(rng.normal(0.06, 0.04)))
        _place(sim, pose)
        return None if sim.min_clearance_m() < clearance_m else pose

    return sample_poses(n, 60 * n, propose)


def trunk_poses(sim: Any, world: Any, n: int, rng: np.random.Generator) -> list[Pose]:
    """Trunk close-ups: :func:`close_poses` aimed at trees from 0.3-1.5 m of the bark, the
    heading within ±1.0 rad of the trunk (it lands anywhere in either camera, out to the edges of
    the 112° view), the vehicle's body at least 5 cm from any surface."""
    return close_poses(sim, world, n, rng, clearance_m=0.05, range_m=(0.3, 1.5), roles=("tree",),
                       heading_spread_rad=1.0)


#: pose samplers of the harness splits (``render_harness_set(..., poses=)``)
POSE_SAMPLERS: dict[str, Callable[..., list[Pose]]] = {
    "line": harness_poses, "close": close_poses, "trunk": trunk_poses}


def captures_along_line(cfg: Any, world: Any, world_seed: int, n: int, seed: int = 0,
                        poses: str = "line") -> tuple[list[Pose], list[Any]]:
    """``n`` poses of ``world`` (:data:`POSE_SAMPLERS` ``poses``; "line": along the start->goal
    line, :func:`harness_poses`), seeded by ``seed`` and ``world_seed``, and the rig's captures
    (``frame_images``) at each."""
    from vehicle.sim import Simulation

    rng = np.random.default_rng([seed, world_seed, 11])
    with Simulation(cfg, world, seed=world_seed) as sim:
        sky = sky_limit_m(sim.rig)
        chosen = POSE_SAMPLERS[poses](sim, world, n, rng)
        caps = []
        for pose in chosen:
            _place(sim, pose)
            caps.append(frame_images(sim.rig.render(sim), sky))
    return chosen, caps


def captures_at(cfg: Any, world: Any, world_seed: int, poses: Sequence[Pose]) -> list[Any]:
    """The rig's captures of ``world`` at given poses (e.g. a world with some obstacles removed, at
    the poses of :func:`captures_along_line`)."""
    from vehicle.sim import Simulation

    with Simulation(cfg, world, seed=world_seed) as sim:
        sky = sky_limit_m(sim.rig)
        out = []
        for pose in poses:
            _place(sim, pose)
            out.append(frame_images(sim.rig.render(sim), sky))
    return out


def render_harness_set(
    worlds: Sequence[str], seeds: Sequence[int], poses_per_world: int, resolution: str,
    seed: int = 0, rig_preset: str = "sim", poses: str = "line",
) -> DepthSet:
    from vehicle.rig import RigConfig
    from vehicle.sim import SimConfig, Simulation
    cfg = SimConfig(rig=RigConfig(preset=rig_preset, resolution=resolution))  # type: ignore[arg-type]
    out = DepthSetBuilder()
    for k, ws in enumerate(seeds):
        world: Any = harness_world(worlds[k % len(worlds)], int(ws))
        rng = np.random.default_rng([seed, int(ws), 11])
        with Simulation(cfg, world, seed=int(ws)) as sim:
            sky = sky_limit_m(sim.rig)
            for pose in POSE_SAMPLERS[poses](sim, world, poses_per_world, rng):
                _place(sim, pose)
                out.add_capture(frame_images(sim.rig.render(sim), sky), int(ws))
    return out.build("harness")


def harness_calibration_yaml(resolution: str, path: Path, rig_preset: str = "sim") -> Path:
    """The vehicle's calibration file of the rig (what the stack reads in the harness)."""
    from vehicle.rig import RigConfig, build_calibration

    preset, w, h = RigConfig(preset=rig_preset, resolution=resolution).resolve()  # type: ignore[arg-type]
    build_calibration(preset, w, h).to_yaml(path)
    return path


def cached_harness_set(
    path: Path, worlds: Sequence[str], seeds: Sequence[int], poses_per_world: int,
    resolution: str, log: Callable[[str], None] = print, seed: int = 0, rig_preset: str = "sim",
    poses: str = "line",
) -> Path:
    """Render (once) and cache a harness split as a DepthSet ``.npz`` at ``path`` (through the
    ``rig_preset`` rig of fixtures/vehicle/rigs)."""
    if not path.exists():
        t0 = time.perf_counter()
        ds = render_harness_set(worlds, seeds, poses_per_world, resolution, seed=seed,
                                rig_preset=rig_preset, poses=poses)
        ds.save(path)
        log(f"{path.name}: {len(ds)} images from {len(seeds)} worlds in "
            f"{time.perf_counter() - t0:.1f}s")
    return path
