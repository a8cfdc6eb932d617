"""Test pairs rendered by the harness's own vehicle/ package (worlds + StereoRig).

The deployment distribution: the worlds the HIL scenarios fly in (``vehicle.worlds`` presets)
seen through ``sim.rig`` (the ``sim`` preset: hfov 82 deg, yaw +-15 deg, baseline 0.10 m). The
vehicle is placed kinematically (``Simulation.reset_pose``) at poses along the start->goal line
at flight altitude with lateral wander and small pitch, skipping poses closer than 0.5 m to an
obstacle. Sky pixels (the rig reports ``far_m``) are marked invalid (0).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pybullet as pb

from depthtrain.data import DepthSet

HARNESS_WORLDS: tuple[str, ...] = ("forest_25", "boxes", "walls", "obstacles3d")


def render_harness_set(
    worlds: Sequence[str], seeds: Sequence[int], poses_per_world: int, resolution: str,
    seed: int = 0, rig_preset: str = "sim",
) -> DepthSet:
    from vehicle.rig import RigConfig
    from vehicle.sim import SimConfig, Simulation
    from vehicle.worlds import generate_world

    cfg = SimConfig(rig=RigConfig(preset=rig_preset, resolution=resolution))  # type: ignore[arg-type]
    rgbs, depths, cams, pairs, wseeds = [], [], [], [], []
    pair = 0
    for k, ws in enumerate(seeds):
        world = generate_world(worlds[k % len(worlds)], int(ws))
        rng = np.random.default_rng([seed, int(ws), 11])
        with Simulation(cfg, world, seed=int(ws)) as sim:
            far = sim.rig.preset.far_m
            start = np.asarray(world.start_enu_m, dtype=float)
            goal = np.asarray(world.goal_enu_m, dtype=float)
            axis = goal - start
            heading = math.atan2(axis[1], axis[0])
            got, tries = 0, 0
            while got < poses_per_world and tries < 40 * poses_per_world:
                tries += 1
                f = rng.uniform(0.0, 0.8)
                pos = start + f * axis
                pos[:2] += rng.normal(0, 2.0) * np.array([-math.sin(heading), math.cos(heading)])
                pos[2] = world.spec.flight_altitude_m + rng.normal(0, 0.3)
                yaw = heading + rng.normal(0, 0.4)
                pitch = rng.normal(0.06, 0.04)
                sim.reset_pose(pos, pb.getQuaternionFromEuler([0.0, pitch, yaw]))
                if sim.min_clearance_m() < 0.5:
                    continue
                frame = sim.rig.render(sim)
                for cam in (frame.left, frame.right):
                    d = np.where(cam.depth >= far * 0.999, 0.0, cam.depth).astype(np.float32)
                    rgbs.append(cam.rgb)
                    depths.append(d)
                    cams.append(cam.camera_id)
                    pairs.append(pair)
                    wseeds.append(int(ws))
                pair += 1
                got += 1
    return DepthSet(np.stack(rgbs), np.stack(depths), np.array(cams, dtype=np.int8),
                    np.array(pairs, dtype=np.int32), np.array(wseeds, dtype=np.int64), "harness")


def harness_calibration_yaml(resolution: str, path: Path, rig_preset: str = "sim") -> Path:
    """The vehicle's calibration file of the rig (what the stack reads in the harness)."""
    from vehicle.rig import RigConfig, build_calibration

    preset, w, h = RigConfig(preset=rig_preset, resolution=resolution).resolve()  # type: ignore[arg-type]
    build_calibration(preset, w, h).to_yaml(path)
    return path
