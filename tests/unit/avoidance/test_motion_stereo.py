"""Depth from the vehicle's own motion (avoidance/motion_stereo.py): a textured plane seen from
two camera positions is put back at its depth; without parallax nothing is claimed; the
relative pose and the NED attitude follow the conventions the pipeline uses."""

from __future__ import annotations

import math

import cv2
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from avoidance.motion_stereo import (
    SweepParams,
    agreeing_depth,
    motion_depth_at_work_size,
    plane_sweep_depth,
    relative_camera_pose,
    rotation_ned_flu,
)

W, H = 160, 120
K = np.array([[80.0, 0.0, 79.5], [0.0, 80.0, 59.5], [0.0, 0.0, 1.0]])


def _texture(seed: int, w: int = W, h: int = H) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.uniform(0, 255, (h, w)).astype(np.float32), (0, 0), 1.2)
    img = (img - img.min()) / (img.max() - img.min()) * 255.0
    return np.repeat(img.astype(np.uint8)[..., None], 3, axis=2)


def _pair(depth_m: float, t: np.ndarray, seed: int = 0, k: np.ndarray = K, w: int = W, h: int = H
          ) -> tuple[np.ndarray, np.ndarray]:
    """(current, earlier) images of a fronto-parallel textured plane ``depth_m`` in front of the
    current camera; X_prev = X_cur + t (no rotation)."""
    cur = _texture(seed, w, h)
    hmat = k @ (np.eye(3) + t.reshape(3, 1) @ np.array([[0.0, 0.0, 1.0]]) / depth_m) @ np.linalg.inv(k)
    # the earlier image: what the current pixel x shows lies at hmat @ x there
    prev = cv2.warpPerspective(cur, hmat, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    return cur, prev


def _interior(z: np.ndarray, m: int = 20) -> np.ndarray:
    return z[m:-m, m:-m]


def test_a_plane_seen_sideways_is_put_at_its_depth() -> None:
    cur, prev = _pair(1.5, np.array([0.25, 0.0, 0.0]))
    z = _interior(plane_sweep_depth(cur, prev, K, np.eye(3), np.array([0.25, 0.0, 0.0]), SweepParams()))
    ok = np.isfinite(z)
    assert ok.mean() > 0.8
    assert np.abs(z[ok] / 1.5 - 1.0).max() < 0.1
    assert abs(float(np.median(z[ok])) - 1.5) < 0.03


def test_without_parallax_nothing_is_claimed() -> None:
    cur = _texture(1)
    z = plane_sweep_depth(cur, cur.copy(), K, np.eye(3), np.zeros(3), SweepParams())
    assert np.isnan(z).all()


def test_a_textureless_image_gives_nothing() -> None:
    flat = np.full((H, W, 3), 128, np.uint8)
    z = plane_sweep_depth(flat, flat.copy(), K, np.eye(3), np.array([0.3, 0.0, 0.0]), SweepParams())
    assert np.isnan(z).all()


@settings(max_examples=12, deadline=None)
@given(depth=st.floats(0.6, 3.0), ang=st.floats(0.0, 2 * math.pi), seed=st.integers(0, 50))
def test_any_sideways_baseline_recovers_the_depth(depth: float, ang: float, seed: int) -> None:
    t = 0.3 * np.array([math.cos(ang), math.sin(ang), 0.0])
    cur, prev = _pair(depth, t, seed)
    z = _interior(plane_sweep_depth(cur, prev, K, np.eye(3), t, SweepParams()))
    ok = np.isfinite(z)
    assert ok.mean() > 0.5
    assert abs(float(np.median(z[ok])) / depth - 1.0) < 0.05


def test_frames_twice_as_wide_are_swept_shrunk_and_agree() -> None:
    k2 = K.copy()
    k2[:2] *= 2.0
    k2[0, 2], k2[1, 2] = 159.5, 119.5
    t = np.array([0.25, 0.0, 0.0])
    cur, prev = _pair(1.5, t, 3, k2, 2 * W, 2 * H)
    z = motion_depth_at_work_size(cur, prev, k2, np.eye(3), t, SweepParams(), 160)
    assert z.shape == (2 * H, 2 * W)
    zi = _interior(z, 40)
    ok = np.isfinite(zi)
    assert ok.mean() > 0.7
    assert abs(float(np.median(zi[ok])) - 1.5) < 0.05


def test_relative_pose_maps_a_point_between_the_two_cameras() -> None:
    rng = np.random.default_rng(4)
    r_bc = rotation_ned_flu(0.3, 0.0, 0.0).T @ rotation_ned_flu(0.0)  # any rotation will do
    t_bc = np.array([0.1, 0.05, 0.02])
    r_cur, p_cur = rotation_ned_flu(0.4, 0.05, -0.1), np.array([1.0, 2.0, -1.5])
    r_prev, p_prev = rotation_ned_flu(0.2, 0.0, 0.03), np.array([0.7, 2.1, -1.45])
    x_cam_cur = rng.normal(size=3)
    world = r_cur @ (r_bc @ x_cam_cur + t_bc) + p_cur
    x_cam_prev = r_bc.T @ (r_prev.T @ (world - p_prev) - t_bc)
    r, t = relative_camera_pose(r_cur, p_cur, r_prev, p_prev, r_bc, t_bc)
    assert np.allclose(r @ x_cam_cur + t, x_cam_prev)


def test_ned_attitude_has_forward_north_at_zero_yaw_and_left_west() -> None:
    r = rotation_ned_flu(0.0)
    assert np.allclose(r @ [1, 0, 0], [1, 0, 0])  # forward = north
    assert np.allclose(r @ [0, 1, 0], [0, -1, 0])  # left = west
    assert np.allclose(r @ [0, 0, 1], [0, 0, -1])  # up = -down
    r90 = rotation_ned_flu(math.pi / 2)
    assert np.allclose(r90 @ [1, 0, 0], [0, 1, 0])  # yaw 90 deg: forward = east
    nose_up = rotation_ned_flu(0.0, 0.0, 0.2)
    assert (nose_up @ [1, 0, 0])[2] < 0  # pitch > 0 raises the nose (NED down < 0)


def test_two_baselines_agree_on_a_surface_and_a_wrong_depth_is_dropped() -> None:
    t1, t2 = np.array([0.25, 0.0, 0.0]), np.array([0.12, 0.05, 0.0])
    cur, prev1 = _pair(2.0, t1, 5)
    _, prev2 = _pair(2.0, t2, 5)
    z1 = plane_sweep_depth(cur, prev1, K, np.eye(3), t1, SweepParams())
    z2 = plane_sweep_depth(cur, prev2, K, np.eye(3), t2, SweepParams())
    both = _interior(agreeing_depth(z1, z2, 0.15))
    assert np.isfinite(both).mean() > 0.5
    assert abs(float(np.nanmedian(both)) - 2.0) < 0.06
    wrong = z2 * 0.7  # a sweep that put the surface 30 % nearer
    assert np.isfinite(agreeing_depth(z1, wrong, 0.15)).mean() < 0.02  # only where z1 itself was off
    assert np.isnan(agreeing_depth(z1, np.full_like(z1, np.nan), 0.15)).all()
