"""Distorted cameras (vehicle.lens): the rendered image follows the calibration's lens model."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pybullet as p
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from vehicle.errors import ConfigError
from vehicle.lens import distort_normalized, lens_render, undistort_pixels
from vehicle.sim import SimConfig, Simulation
from vehicle.worlds import World

pytestmark = pytest.mark.property
SETTINGS = settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
CAL = Path(__file__).resolve().parents[2] / "fixtures" / "vehicle" / "calibrations"
F64 = NDArray[np.float64]
RIGS = {"fisheye": CAL / "flight_fisheye_kalibr.yaml", "plumb_bob": CAL / "ros_pair" / "pair.yaml"}


#: TinyRenderer's known offset: it draws a point (+0.5, -0.5) px (u, v) off the OpenCV pixel the
#: projection matrix asks for, in the image it renders (tests/property/test_vehicle_rig.py,
#: RENDER_OFFSET_PX, kept visible there by a strict xfail). A distorted camera renders a wide
#: pinhole image, so the offset is in wide-render pixels, and the remap carries it through the lens.
RENDER_OFFSET_PX = np.array([0.5, -0.5])
#: Quantisation of the marker's centroid: the mean of the pixel centres inside a disc of radius
#: r >= 1.75 px is within 0.31 px (per axis) of the disc's centre at the worst sub-pixel position;
#: TinyRenderer's faceted sphere, measured on the undistorted 160x120 rig, came within 0.38 px in
#: 600 markers of 2.5 px radius.
CENTROID_QUANT_PX = 0.4


@pytest.fixture(scope="module", params=sorted(RIGS))
def sim(request: pytest.FixtureRequest) -> Iterator[Simulation]:
    with Simulation(SimConfig(rig={"file": str(RIGS[request.param])}), World.custom([])) as s:
        yield s


def _expected_pixel(sim: Simulation, cam: str, xy: F64) -> tuple[F64, F64]:
    """Where the marker on the normalized ray ``xy`` should render in the distorted image, and the
    tolerance per axis (u, v).

    Expected: the point's pixel in the wide render, moved by RENDER_OFFSET_PX, mapped back through
    the lens. Tolerance: the depth image is remapped nearest-neighbour, so each camera pixel shows
    the wide pixel nearest its ray, up to half a wide pixel off (0.5 |J^-1| summed over a row, J the
    wide-from-camera Jacobian, in camera pixels; at most 0.5 px on these rigs, 0.39 px in u at the
    fisheye's centre by where the wide grid falls), plus CENTROID_QUANT_PX.
    """
    c = sim.rig.calibration.cameras[cam]
    lens = sim.rig.lens[cam]
    k, model, d = c.camera_matrix, c.distortion_model, c.distortion
    f, cw = lens.render_k[0, 0], lens.render_k[:2, 2]
    wide = f * xy + cw + RENDER_OFFSET_PX
    uv = distort_normalized(((wide - cw) / f)[None], k, model, d)[0]
    h = 0.5
    m = f * undistort_pixels(uv + np.array([[h, 0.0], [-h, 0.0], [0.0, h], [0.0, -h]]), k, model, d) + cw
    jac = np.stack([m[0] - m[1], m[2] - m[3]], axis=1) / (2 * h)  # d(wide) / d(camera)
    return uv, 0.5 * np.abs(np.linalg.inv(jac)).sum(axis=1) + CENTROID_QUANT_PX


def _marker(sim: Simulation, cam: str, u0: float, v0: float, dist: float) -> tuple[F64, F64, F64]:
    """Render a small sphere on the lens model's ray of pixel (u0, v0) at ``dist``; return its
    expected pixel and tolerance (:func:`_expected_pixel`) and its centroid; check its depth."""
    sim.reset_pose([0.0, 0.0, 20.0])
    cal = sim.rig.calibration
    c = cal.cameras[cam]
    assert cam in sim.rig.lens  # the camera really is rendered through a lens
    xy = undistort_pixels(np.array([[u0, v0]]), c.camera_matrix, c.distortion_model, c.distortion)[0]
    ray = np.array([xy[0], xy[1], 1.0]) * dist
    c_pos, r_wc = sim.rig.camera_pose_enu(sim, cam)  # type: ignore[arg-type]
    point = c_pos + r_wc @ ray
    uv, z = sim.rig.project(sim, cam, point)  # type: ignore[arg-type]
    assert np.allclose(uv[0], [u0, v0], atol=1e-3) and z[0] == pytest.approx(dist)
    # 2.5 px in radius (5 px across) where the lens is at its widest sampling (its focal, at the centre)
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
    assert abs(float(np.median(img.depth[vv, uu])) - dist) < radius + 0.02 * dist
    expected, tol = _expected_pixel(sim, cam, xy)
    return expected, tol, np.array([uu.mean(), vv.mean()])


@given(cam=st.sampled_from(["left", "right"]), dist=st.floats(2.0, 12.0),
       fu=st.floats(0.04, 0.96), fv=st.floats(0.06, 0.94))
# The fisheye's centre column, u0 = 79.5: the centroid at 80.5 failed |centroid - u0| < 1.0. It is
# expected at 79.99 (the renderer's offset) and sits 0.51 px off that (0.39 px nearest-neighbour
# remap at the centre column, 0.12 px quantisation), inside the 0.89 px tolerance.
@example(cam="left", dist=2.0, fu=0.5, fv=0.33203125)
@SETTINGS
def test_marker_renders_at_the_distorted_pixel(sim: Simulation, cam: str, dist: float, fu: float, fv: float) -> None:
    """A small sphere on the ray of pixel (u0, v0), as the lens model maps it, shows up at
    (u0, v0) of the rendered (distorted) image (plus the renderer's known offset, within the
    remap's and the pixel grid's quantisation), at its depth; the rig's project() agrees."""
    cal = sim.rig.calibration
    u0, v0 = fu * (cal.image_width - 1), fv * (cal.image_height - 1)
    expected, tol, centroid = _marker(sim, cam, u0, v0, dist)
    assert np.all(np.abs(centroid - expected) < tol), (centroid, expected, tol)


def test_lens_adds_no_systematic_pixel_offset(sim: Simulation) -> None:
    """Over markers at scattered sub-pixel positions the lens rendering's error averages out: a
    pixel-centre convention slip in the remap, undistort_pixels or project() would show as a mean
    of 0.5 or 1 px (measured over 300 markers per camera: |mean| <= 0.03 px, sd 0.15 to 0.22 px)."""
    cal = sim.rig.calibration
    rng = np.random.default_rng(0)
    for cam in ("left", "right"):
        errs = []
        for _ in range(40):
            u0 = rng.uniform(0.04, 0.96) * (cal.image_width - 1)
            v0 = rng.uniform(0.06, 0.94) * (cal.image_height - 1)
            expected, _, centroid = _marker(sim, cam, u0, v0, float(rng.uniform(2.0, 12.0)))
            errs.append(centroid - expected)
        mean = np.mean(errs, axis=0)
        assert np.all(np.abs(mean) < 0.12), f"{cam}: mean marker offset {mean} px"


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
