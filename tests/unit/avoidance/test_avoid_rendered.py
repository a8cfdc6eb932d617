"""Stereo depth on pairs rendered by the vehicle's rig (tests may import vehicle/)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import vehicle.sim as vehicle_sim
import vehicle.worlds as vehicle_worlds
from avoidance.calibration import LEFT, RIGHT, load_calibration
from avoidance.config import StereoConfig


@pytest.mark.slow
@pytest.mark.parametrize(("generator", "seed"), [("forest", 1), ("forest", 2)])
def test_rendered_pair_stereo_median_error_within_5_percent(tmp_path: Path, generator: str, seed: int) -> None:
    from avoidance.stereo import StereoDepth

    world = vehicle_worlds.generate_world(vehicle_worlds.WorldSpec(generator=generator), seed=seed)
    with vehicle_sim.Simulation(vehicle_sim.SimConfig(), world, seed=0) as sim:
        # at flight altitude (on the ground the cameras sit 2 cm up and see the ground at
        # 0.1-1 m, below the stereo's minimum range f·B/num_disparities ≈ 0.6 m)
        x, y, _z = world.start_enu_m
        sim.reset_pose((x, y, world.flight_altitude_m))
        sim.rig.calibration.to_yaml(tmp_path / "rig.yaml")
        frame = sim.rig.render(sim)
    calib = load_calibration(tmp_path / "rig.yaml")
    assert (calib.image_width, calib.image_height) == (320, 240)
    st = StereoDepth(calib, StereoConfig()).compute(frame.left.rgb, frame.right.rgb)
    for cam, img in ((LEFT, frame.left), (RIGHT, frame.right)):
        gt = img.depth
        m = np.isfinite(st[cam]) & (gt < 6.0)
        assert m.sum() > 500, f"camera {cam}: only {m.sum()} stereo points nearer than 6 m"
        rel = np.abs(st[cam][m] - gt[m]) / gt[m]
        assert float(np.median(rel)) <= 0.05
