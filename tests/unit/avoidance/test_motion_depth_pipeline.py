"""The motion depth inside the pipeline (``corridor.motion_stereo_max_m``): frames of a textured
wall ray-cast from the rig's own cameras at NED poses along a heading; the network reads the
wall far (as it does near surfaces at the view's sides), and the motion depth puts the wall's
points where the wall is, in the body frame the corridor law uses. Wrong NED, yaw or mounting
conventions put them elsewhere."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from avoidance.calibration import LEFT, RIGHT, RigCalibration
from avoidance.config import load_config
from avoidance.corridor import CameraRays, points_from_depth
from avoidance.mono import OracleDepthEstimator
from avoidance.motion_stereo import rotation_ned_flu
from avoidance.pipeline import AvoidancePipeline

ALT_M = 1.5
W, H = 160, 120
_TEX = cv2.GaussianBlur(np.random.default_rng(0).uniform(0, 255, (400, 400)).astype(np.float32), (0, 0), 1.0)
_TEX = ((_TEX - _TEX.min()) / (_TEX.max() - _TEX.min()) * 255).astype(np.float32)


def _render(calib: RigCalibration, cam_id: int, p_ned: np.ndarray, yaw: float, wall_m: float) -> np.ndarray:
    """The camera's image of a wall across the heading ``wall_m`` ahead of the NED origin
    (textured 8 m wide, 0-3 m high, 2 cm texels), sky flat grey elsewhere."""
    cam = calib.camera(cam_id)
    r_ned_cam = rotation_ned_flu(yaw) @ cam.R_body_camera
    centre = p_ned + rotation_ned_flu(yaw) @ cam.t_body_camera
    xs, ys = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    rays = np.linalg.inv(cam.K) @ np.stack([xs.ravel(), ys.ravel(), np.ones(W * H)])
    d = r_ned_cam @ rays  # NED directions of unit-z rays
    fwd = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    lat = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
    s = (wall_m - fwd @ centre) / np.maximum(fwd @ d, 1e-9)
    pt = centre[:, None] + s * d
    u = (lat @ pt + 4.0) / 0.02
    v = (pt[2] + 3.0) / 0.02  # NED down: 0-3 m up is d in [-3, 0]
    hit = (fwd @ d > 1e-6) & (u >= 0) & (u < 399) & (v >= 0) & (v < 150)
    grey = cv2.remap(_TEX, u.reshape(H, W).astype(np.float32), v.reshape(H, W).astype(np.float32),
                     cv2.INTER_LINEAR)
    img = np.where(hit.reshape(H, W), grey, 200.0).astype(np.uint8)
    return np.repeat(img[..., None], 3, axis=2)


def _pipeline(**corridor: float) -> AvoidancePipeline:
    cfg = load_config()
    cfg = cfg.model_copy(update={"corridor": cfg.corridor.model_copy(update=corridor)})
    return AvoidancePipeline(RigCalibration.symmetric(W, H), cfg, OracleDepthEstimator(cfg.mono.oracle, seed=0))


def _fly(p: AvoidancePipeline, yaw: float, speed_mps: float, wall_m: float, steps: int = 5):
    """Frames at 10 Hz along the heading; returns the last frame's motion points (body frame)."""
    calib = p.calib
    far = {c: np.full((H, W), 30.0, np.float32) for c in (LEFT, RIGHT)}  # the network misses the wall
    geo = p._geometry(W, H)
    fwd = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    out: dict[int, np.ndarray] = {}
    pos = np.zeros(3)
    for k in range(steps):
        pos = fwd * speed_mps * 0.1 * k + np.array([0.0, 0.0, -ALT_M])
        rgb = {c: _render(calib, c, pos, yaw, wall_m) for c in (LEFT, RIGHT)}
        out = p._motion_depths(rgb, far, geo, tuple(pos), yaw, None, k * 100_000_000, None)
    pts = [points_from_depth(md, CameraRays(geo.rays[c].rays_flu, geo.rays[c].origin_flu_m, 1), ALT_M,
                             p.cfg.corridor) for c, md in out.items()]
    ahead = wall_m - float(fwd @ pos)
    return (np.concatenate(pts) if pts else np.zeros((0, 2))), ahead


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.0])
@pytest.mark.parametrize("agree", [0.0, 0.15])
def test_a_wall_the_network_misses_is_put_where_it_is(yaw: float, agree: float) -> None:
    p = _pipeline(motion_stereo_max_m=3.0, motion_agree=agree)
    pts, ahead = _fly(p, yaw, 1.5, 2.6)
    assert ahead == pytest.approx(2.0)
    assert len(pts) > 50
    # forward (body) distance of the wall's points: the camera sits ahead of the body origin
    assert np.median(pts[:, 0]) == pytest.approx(ahead, abs=0.12)
    assert np.percentile(np.abs(pts[:, 0] - ahead), 90) < 0.3


def test_no_baseline_no_motion_depth_and_off_is_off() -> None:
    hover = _pipeline(motion_stereo_max_m=3.0)
    pts, _ = _fly(hover, 0.3, 0.0, 2.0)
    assert len(pts) == 0  # a hovering vehicle has no parallax: nothing is claimed
    off = _pipeline(motion_stereo_max_m=0.0)
    pts, _ = _fly(off, 0.3, 1.5, 2.6)
    assert len(pts) == 0 and off._motion_hist == []
