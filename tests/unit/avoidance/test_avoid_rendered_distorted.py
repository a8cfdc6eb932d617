"""Round trip of a distorted calibration: the harness renders through the lens, the stack
undistorts, and stereo depth is as accurate as on a pinhole rig with the very same rays.

The pinhole twin is the stack's own undistorted calibration (avoidance.undistort), rendered by
the harness as an ideal pinhole: same poses, same pixels, same rays. Its depth image is also
the ground truth of the distorted round trip, pixel for pixel.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import vehicle.sim as vehicle_sim
import vehicle.worlds as vehicle_worlds
from avoidance.calibration import LEFT, RIGHT, load_calibration
from avoidance.config import StereoConfig
from avoidance.stereo import StereoDepth
from avoidance.undistort import Undistorter

CAL = Path(__file__).resolve().parents[3] / "fixtures" / "vehicle" / "calibrations"


def _render(rig_file: Path, seed: int, out: Path) -> tuple[Path, vehicle_sim.StereoFrame]:
    world = vehicle_worlds.generate_world(vehicle_worlds.WorldSpec(generator="forest"), seed=seed)
    cfg = vehicle_sim.SimConfig(rig={"file": str(rig_file), "width": 320, "height": 240})
    with vehicle_sim.Simulation(cfg, world, seed=0) as sim:
        x, y, _z = world.start_enu_m
        sim.reset_pose((x, y, world.flight_altitude_m))
        sim.rig.calibration.to_yaml(out)  # what the harness gives the stack
        return out, sim.rig.render(sim)


def _errors(st: dict[int, np.ndarray], gt: dict[int, np.ndarray]) -> tuple[float, int]:
    rel, n = [], 0
    for c in (LEFT, RIGHT):
        m = np.isfinite(st[c]) & (gt[c] < 6.0)
        n += int(m.sum())
        rel.append(np.abs(st[c][m] - gt[c][m]) / gt[c][m])
    return float(np.median(np.concatenate(rel))), n


@pytest.mark.slow
@pytest.mark.parametrize("lens", ["flight_fisheye_kalibr.yaml", "ros_pair/pair.yaml"])
@pytest.mark.parametrize("seed", [1, 2])
def test_distorted_round_trip_keeps_the_pinhole_stereo_accuracy(tmp_path: Path, lens: str, seed: int) -> None:
    dist_yaml, dist_frame = _render(CAL / lens, seed, tmp_path / "distorted.yaml")
    und = Undistorter(load_calibration(dist_yaml))
    assert und.active
    und.pinhole.to_yaml(tmp_path / "pinhole_twin.yaml")
    _, pin_frame = _render(tmp_path / "pinhole_twin.yaml", seed, tmp_path / "twin_written.yaml")
    assert not Undistorter(load_calibration(tmp_path / "twin_written.yaml")).active
    stereo = StereoDepth(und.pinhole, StereoConfig())
    gt = {LEFT: pin_frame.left.depth, RIGHT: pin_frame.right.depth}
    # the distorted images really are different from the pinhole ones before undistortion
    assert float(np.mean(np.abs(dist_frame.left.rgb.astype(float) - pin_frame.left.rgb.astype(float)))) > 5.0
    st_pin = stereo.compute(pin_frame.left.rgb, pin_frame.right.rgb)
    st_dist = stereo.compute(und.rgb(LEFT, dist_frame.left.rgb), und.rgb(RIGHT, dist_frame.right.rgb))
    e_pin, n_pin = _errors(st_pin, gt)
    e_dist, n_dist = _errors(st_dist, gt)
    assert n_pin > 5000 and n_dist >= 0.85 * n_pin, (n_dist, n_pin)
    assert e_dist <= e_pin + 0.01, (e_dist, e_pin)
    assert e_dist <= 0.08
    # the harness's own (distorted) oracle depth, undistorted by the stack, is the twin's depth
    d_und = und.depth(LEFT, dist_frame.left.depth)
    near = gt[LEFT] < 10.0
    assert float(np.median(np.abs(d_und[near] - gt[LEFT][near]) / gt[LEFT][near])) < 0.01
