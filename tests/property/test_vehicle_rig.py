"""Rig properties: a known 3-D point projects to the expected pixel; a plane's z-depth is right within 1 %."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pybullet as p
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from vehicle.sim import SimConfig, Simulation
from vehicle.worlds import World

pytestmark = pytest.mark.property
SETTINGS = settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@pytest.fixture(scope="module")
def sim() -> Iterator[Simulation]:
    with Simulation(SimConfig(rig={"resolution": "160x120"}), World.custom([])) as s:
        yield s


#: Where TinyRenderer puts a point, in pixel indices, relative to the calibration's projection
#: (OpenCV convention: pixel centres at integers). Measured over 60 random markers: u +0.52,
#: v -0.50 px (std 0.08 / 0.10), the same for both cameras: the rendered images sit half a pixel
#: off the calibration the stack is given. A known defect, kept visible by the strict xfail below;
#: fixing it changes every rendered image, so every flight.
RENDER_OFFSET_PX = (0.5, -0.5)


def _marker_centroid(sim: Simulation, cam: str, dist: float, fx: float, fy: float) -> tuple[float, float, float, float]:
    """Render a ~2 px sphere at the ray of pixel (u0, v0); return u0, v0 and the marker's centroid."""
    sim.reset_pose([0.0, 0.0, 20.0])
    cal = sim.rig.calibration
    k = cal.cameras[cam].camera_matrix
    w, h = cal.image_width, cal.image_height
    u0, v0 = k[0, 2] + fx * (w / 2 - 6), k[1, 2] + fy * (h / 2 - 6)
    ray = np.linalg.solve(k, [u0, v0, 1.0]) * dist
    c_pos, r_wc = sim.rig.camera_pose_enu(sim, cam)  # type: ignore[arg-type]
    point = c_pos + r_wc @ ray
    radius = 2.0 * dist / k[0, 0]
    background = sim.rig.render_camera(sim, cam)  # type: ignore[arg-type]
    vis = p.createVisualShape(p.GEOM_SPHERE, radius=radius, physicsClientId=sim.client_id)
    body = p.createMultiBody(0, -1, vis, basePosition=point.tolist(), physicsClientId=sim.client_id)
    try:
        img = sim.rig.render_camera(sim, cam)  # type: ignore[arg-type]
    finally:
        p.removeBody(body, physicsClientId=sim.client_id)
    vv, uu = np.nonzero(img.depth < background.depth - 1e-3)
    assert len(uu) > 0, "marker not rendered"
    return u0, v0, float(uu.mean()), float(vv.mean())


@pytest.mark.xfail(strict=True, reason="rendered images sit half a pixel off the calibration (RENDER_OFFSET_PX)")
def test_render_matches_the_calibration_to_a_quarter_pixel(sim: Simulation) -> None:
    errs = []
    for cam in ("left", "right"):
        for fx, fy in ((-0.5, 0.3), (0.0, 0.0), (0.6, -0.4)):
            u0, v0, uc, vc = _marker_centroid(sim, cam, 6.0, fx, fy)
            errs.append((uc - u0, vc - v0))
    assert np.abs(np.mean(errs, axis=0)).max() < 0.25


@given(
    cam=st.sampled_from(["left", "right"]),
    dist=st.floats(2.0, 20.0),
    fx=st.floats(-0.8, 0.8),
    fy=st.floats(-0.8, 0.8),
)
@example(cam="right", dist=16.33, fx=-0.43, fy=-0.72)  # 0.78 px from the projection: failed the 0.75 px bound
@SETTINGS
def test_point_projects_to_expected_pixel(sim: Simulation, cam: str, dist: float, fx: float, fy: float) -> None:
    sim.reset_pose([0.0, 0.0, 20.0])
    cal = sim.rig.calibration
    k = cal.cameras[cam].camera_matrix
    w, h = cal.image_width, cal.image_height
    u0, v0 = k[0, 2] + fx * (w / 2 - 6), k[1, 2] + fy * (h / 2 - 6)
    ray = np.linalg.solve(k, [u0, v0, 1.0]) * dist
    c_pos, r_wc = sim.rig.camera_pose_enu(sim, cam)  # type: ignore[arg-type]
    point = c_pos + r_wc @ ray
    uv, z = sim.rig.project(sim, cam, point)  # type: ignore[arg-type]
    assert np.allclose(uv[0], [u0, v0], atol=1e-9) and z[0] == pytest.approx(dist)
    radius = 2.0 * dist / k[0, 0]  # about 2 px
    background = sim.rig.render_camera(sim, cam)  # type: ignore[arg-type]
    vis = p.createVisualShape(p.GEOM_SPHERE, radius=radius, physicsClientId=sim.client_id)
    body = p.createMultiBody(0, -1, vis, basePosition=point.tolist(), physicsClientId=sim.client_id)
    try:
        img = sim.rig.render_camera(sim, cam)  # type: ignore[arg-type]
    finally:
        p.removeBody(body, physicsClientId=sim.client_id)
    vv, uu = np.nonzero(img.depth < background.depth - 1e-3)
    assert len(uu) > 0, "marker not rendered"
    # the centroid of a ~13-pixel marker, against the projection plus the renderer's known offset
    assert abs(uu.mean() - (u0 + RENDER_OFFSET_PX[0])) < 0.35 and abs(vv.mean() - (v0 + RENDER_OFFSET_PX[1])) < 0.35
    assert abs(float(np.median(img.depth[vv, uu])) - (dist - radius * 0.7)) < 0.02 * dist


@given(dist=st.floats(1.0, 30.0), yaw=st.floats(-0.5, 0.5), cam=st.sampled_from(["left", "right"]))
@SETTINGS
def test_plane_z_depth_within_one_percent(sim: Simulation, dist: float, yaw: float, cam: str) -> None:
    # Body yaw so that the camera looks along +x; a wall (yawed by `yaw`) at `dist` in front.
    cam_yaw = math.radians(sim.rig.preset.yaw_deg) * (1 if cam == "left" else -1)
    q = p.getQuaternionFromEuler([0.0, 0.0, -cam_yaw])
    sim.reset_pose([0.0, 0.0, 200.0], q)  # so high that the ground is beyond far_m
    c_pos, r_wc = sim.rig.camera_pose_enu(sim, cam)  # type: ignore[arg-type]
    assert np.allclose(r_wc[:, 2], [1.0, 0.0, 0.0], atol=1e-9)
    n = np.array([math.cos(yaw), math.sin(yaw), 0.0])  # wall normal, facing -n toward the camera
    centre = c_pos + np.array([dist, 0.0, 0.0])
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.05, 200.0, 200.0], physicsClientId=sim.client_id)
    vis = p.createVisualShape(p.GEOM_BOX, halfExtents=[0.05, 200.0, 200.0], physicsClientId=sim.client_id)
    body = p.createMultiBody(0, col, vis, basePosition=(centre + 0.05 * n).tolist(),
                             baseOrientation=p.getQuaternionFromEuler([0, 0, yaw]), physicsClientId=sim.client_id)
    try:
        img = sim.rig.render_camera(sim, cam)  # type: ignore[arg-type]
    finally:
        p.removeBody(body, physicsClientId=sim.client_id)
    k = sim.rig.calibration.cameras[cam].camera_matrix
    hh, ww = img.depth.shape
    vv, uu = np.mgrid[0:hh, 0:ww]
    rays_c = np.stack([(uu - k[0, 2]) / k[0, 0], (vv - k[1, 2]) / k[1, 1], np.ones_like(uu, dtype=float)], -1)
    rays_w = rays_c @ r_wc.T
    # Plane n . x = n . centre; point c + Z * ray_w  ->  Z = n.(centre - c) / n.ray_w
    z_exp = float(n @ (centre - c_pos)) / (rays_w @ n)
    ok = z_exp < sim.rig.preset.far_m * 0.95
    rel = np.abs(img.depth[ok] - z_exp[ok]) / z_exp[ok]
    assert ok.mean() > 0.5 and float(np.quantile(rel, 0.99)) < 0.01
