"""The rendering both depth-data generators share: poses, sky, and vehicle/'s pybullet camera model."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pytest

from depthtrain.render import Pose, frame_images, sample_poses, sky_limit_m
from depthtrain.scenes import SKY_BUFFER, build_scene, procedural_rig
from vehicle.errors import ConfigError
from vehicle.rig import (
    RigPreset,
    StaticPose,
    StereoRig,
    build_calibration,
    depth_buffer_to_z,
    rotation_yaw_pitch,
)


def test_sample_poses_counts_refusals_as_tries() -> None:
    calls: list[int] = []

    def propose(poses: Sequence[Pose]) -> Pose | None:
        calls.append(len(poses))
        return None if len(calls) % 3 else Pose(np.zeros(3), float(len(calls)), 0.0)

    got = sample_poses(2, 100, propose)
    assert [p.yaw_rad for p in got] == [3.0, 6.0] and len(calls) == 6
    calls.clear()
    assert len(sample_poses(5, 7, propose)) == 2 and len(calls) == 7


@pytest.mark.parametrize("preset", ["sim", "flight"])
def test_the_sky_limit_is_the_depth_buffer_rule_the_procedural_sets_were_made_with(preset: str) -> None:
    rig = procedural_rig(preset, 64, 48)
    near, far = rig.preset.near_m, rig.preset.far_m
    # every float32 depth-buffer value of the last 0.1 % before the far plane, and a sample below
    top = np.arange(np.float32(0.999).view(np.int32), np.float32(1.0).view(np.int32) + 1, dtype=np.int32)
    zb = np.concatenate([top.view(np.float32), np.linspace(0, 0.999, 5001, dtype=np.float32)])
    z = depth_buffer_to_z(zb, near, far)
    old = (zb.astype(np.float64) >= SKY_BUFFER) | (z >= far * 0.999)
    assert np.array_equal(z >= sky_limit_m(rig, SKY_BUFFER), old)
    assert np.array_equal(z >= sky_limit_m(rig), z >= far * 0.999)


def test_the_pybullet_camera_model_looks_where_the_calibration_says() -> None:
    rig = procedural_rig("flight", 160, 120)
    pos = np.array([1.0, -2.0, 1.5])
    src = StaticPose(0, pos, rotation_yaw_pitch(0.4, 0.1))
    for cam in ("left", "right"):
        eye, target, up = rig.look_at_enu(src, cam)  # type: ignore[arg-type]
        c_pos, r_wc = rig.camera_pose_enu(src, cam)  # type: ignore[arg-type]
        assert np.allclose(eye, c_pos, atol=1e-12)
        assert np.allclose(target - eye, r_wc[:, 2], atol=1e-12) and np.allclose(up, -r_wc[:, 1], atol=1e-12)
    # its view and projection are PyBullet's float32 ones, within float32 noise of the calibrated ones
    exact = StereoRig(rig.preset, 160, 120)
    for cam in ("left", "right"):
        v_pb = np.array(rig.view_matrix(src, cam))  # type: ignore[arg-type]
        v_cal = np.array(exact.view_matrix(src, cam))  # type: ignore[arg-type]
        assert np.allclose(v_pb, v_cal, atol=1e-5) and not np.array_equal(v_pb, v_cal)
        assert np.allclose(rig._proj[cam], exact._proj[cam], rtol=1e-6)


def test_the_pybullet_camera_model_refuses_a_distorted_camera() -> None:
    pr = RigPreset(name="d", hfov_deg=82.0, total_hfov_deg=112.0, baseline_m=0.1)
    cal = build_calibration(pr, 64, 48)
    for c in cal.cameras.values():
        c.distortion[0] = -0.1
    StereoRig(pr, 64, 48, calibration=cal)
    with pytest.raises(ConfigError, match="pinhole"):
        StereoRig(pr, 64, 48, calibration=cal, camera_model="pybullet")


def test_a_styles_light_and_shadows_reach_the_render() -> None:
    scene = build_scene("forest", 3)
    try:
        rig = procedural_rig("sim", 64, 48)
        pose = Pose(np.array([0.0, 0.0, 2.0]), 0.0, 0.1)
        src = StaticPose(scene.client, pose.position_enu_m, rotation_yaw_pitch(pose.yaw_rad, pose.pitch_rad))
        lit = scene.render(rig, pose)
        assert np.array_equal(lit.left.rgb, rig.render(src, scene.style_spec.light).left.rgb)
        plain = rig.render(src)  # no Lighting: TinyRenderer's default light, no shadows (as flights)
        assert not np.array_equal(lit.left.rgb, plain.left.rgb)
        assert np.array_equal(lit.left.depth, plain.left.depth)
        images = frame_images(lit, sky_limit_m(rig, SKY_BUFFER))
        assert [c for c, _, _ in images] == [0, 1]
        assert all(np.any(d == 0.0) and float(d.max()) < sky_limit_m(rig, SKY_BUFFER) for _, _, d in images)
    finally:
        scene.close()
