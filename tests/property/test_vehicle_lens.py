"""Distorted cameras (vehicle.lens): the rendered image follows the calibration's lens model."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pybullet as p
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vehicle.errors import ConfigError
from vehicle.lens import distort_normalized, lens_render, undistort_pixels
from vehicle.sim import SimConfig, Simulation
from vehicle.worlds import World

pytestmark = pytest.mark.property
SETTINGS = settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
CAL = Path(__file__).resolve().parents[2] / "fixtures" / "vehicle" / "calibrations"
RIGS = {"fisheye": CAL / "flight_fisheye_kalibr.yaml", "plumb_bob": CAL / "ros_pair" / "pair.yaml"}


@pytest.fixture(scope="module", params=sorted(RIGS))
def sim(request: pytest.FixtureRequest) -> Iterator[Simulation]:
    with Simulation(SimConfig(rig={"file": str(RIGS[request.param])}), World.custom([])) as s:
        yield s


@given(cam=st.sampled_from(["left", "right"]), dist=st.floats(2.0, 12.0),
       fu=st.floats(0.04, 0.96), fv=st.floats(0.06, 0.94))
@SETTINGS
def test_marker_renders_at_the_distorted_pixel(sim: Simulation, cam: str, dist: float, fu: float, fv: float) -> None:
    """A small sphere on the ray of pixel (u0, v0), as the lens model maps it, shows up at
    (u0, v0) of the rendered (distorted) image, at its depth; the rig's project() agrees."""
    sim.reset_pose([0.0, 0.0, 20.0])
    cal = sim.rig.calibration
    c = cal.cameras[cam]
    assert cam in sim.rig.lens  # the camera really is rendered through a lens
    u0, v0 = fu * (cal.image_width - 1), fv * (cal.image_height - 1)
    xy = undistort_pixels(np.array([[u0, v0]]), c.camera_matrix, c.distortion_model, c.distortion)[0]
    ray = np.array([xy[0], xy[1], 1.0]) * dist
    c_pos, r_wc = sim.rig.camera_pose_enu(sim, cam)  # type: ignore[arg-type]
    point = c_pos + r_wc @ ray
    uv, z = sim.rig.project(sim, cam, point)  # type: ignore[arg-type]
    assert np.allclose(uv[0], [u0, v0], atol=1e-3) and z[0] == pytest.approx(dist)
    # about 2.5 px across where the lens is at its widest sampling (its focal, at the centre)
    radius = 2.5 * dist / c.camera_matrix[0, 0]
    background = sim.rig.render_camera(sim, cam)  # type: ignore[arg-type]
    vis = p.createVisualShape(p.GEOM_SPHERE, radius=radius, physicsClientId=sim.client_id)
    body = p.createMultiBody(0, -1, vis, basePosition=point.tolist(), physicsClientId=sim.client_id)
    try:
        img = sim.rig.render_camera(sim, cam)  # type: ignore[arg-type]
    finally:
        p.removeBody(body, physicsClientId=sim.client_id)
    assert img.rgb.shape == (cal.image_height, cal.image_width, 3)
    vv, uu = np.nonzero(img.depth < background.depth - 1e-3)
    assert len(uu) > 0, "marker not rendered"
    assert abs(uu.mean() - u0) < 1.0 and abs(vv.mean() - v0) < 1.0
    assert abs(float(np.median(img.depth[vv, uu])) - dist) < radius + 0.02 * dist


@given(k1=st.floats(-0.3, 0.05), k2=st.floats(-0.02, 0.05), p1=st.floats(-0.002, 0.002), p2=st.floats(-0.002, 0.002))
@settings(max_examples=25, deadline=None)
def test_plumb_bob_inverse_round_trips(k1: float, k2: float, p1: float, p2: float) -> None:
    k = np.array([[90.0, 0.0, 79.5], [0.0, 90.0, 59.5], [0.0, 0.0, 1.0]])
    d = np.array([k1, k2, p1, p2, 0.0])
    try:
        lens = lens_render(k, "plumb_bob", d, 160, 120)
    except ConfigError as exc:  # a model that folds over inside the image is refused, by name
        assert "cannot be inverted" in str(exc)
        return
    grid = np.stack(np.meshgrid(np.arange(160.0), np.arange(120.0)), -1).reshape(-1, 2)
    f, cx, cy = lens.render_k[0, 0], lens.render_k[0, 2], lens.render_k[1, 2]
    xy = np.stack([(lens.map_x.ravel() - cx) / f, (lens.map_y.ravel() - cy) / f], 1)
    assert np.max(np.abs(distort_normalized(xy, k, "plumb_bob", d) - grid)) < 0.05
    w, h = lens.render_size  # every camera pixel looks inside the wide render
    assert lens.map_x.min() >= 0 and lens.map_x.max() <= w - 1 and lens.map_y.min() >= 0 and lens.map_y.max() <= h - 1


def test_folding_distortion_is_refused_with_the_camera_named() -> None:
    k = np.array([[60.0, 0.0, 79.5], [0.0, 60.0, 59.5], [0.0, 0.0, 1.0]])
    with pytest.raises(ConfigError, match="rig camera left: the plumb_bob distortion cannot be inverted"):
        lens_render(k, "plumb_bob", np.array([-0.9, 0.0, 0.0, 0.0, 0.0]), 160, 120, "rig camera left")
