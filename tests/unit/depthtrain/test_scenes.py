"""Procedural scenes: deterministic per seed, plausible depth, vehicle/'s rig presets."""

from __future__ import annotations

import numpy as np
import pytest

from depthtrain.errors import TrainConfigError
from depthtrain.generate import render_set
from depthtrain.render import Pose, frame_images, sky_limit_m
from depthtrain.scenes import FAR_M, NEAR_M, SKY_BUFFER, build_scene, flight_poses, procedural_rig


def test_deterministic_per_seed_and_style() -> None:
    a = render_set(["forest"], [3], 2, 64, 48, seed=1, name="a")
    b = render_set(["forest"], [3], 2, 64, 48, seed=1, name="b")
    c = render_set(["forest"], [4], 2, 64, 48, seed=1, name="c")
    assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.depth, b.depth)
    assert not np.array_equal(a.depth, c.depth)
    assert len(a) == 4 and list(a.camera) == [0, 1, 0, 1] and list(a.pair) == [0, 0, 1, 1]


def test_depth_is_metric_z_and_masked_beyond_far() -> None:
    scene = build_scene("urban", 5)
    try:
        rig = procedural_rig("sim", 64, 48)
        # level camera 2 m above flat ground looking along +x: the bottom image row sees the
        # ground at z-depth = h / tan(angle below the axis)
        frame = scene.render(rig, Pose(np.array([-20.0, 0.0, 2.0]), np.pi, 0.0))
        (cam, rgb, depth), _ = frame_images(frame, sky_limit_m(rig, SKY_BUFFER))
        assert cam == 0 and rgb.dtype == np.uint8 and rgb.shape == (48, 64, 3)
        assert depth.dtype == np.float32 and depth.shape == (48, 64)
        valid = depth[depth > 0]
        assert valid.size > 0 and float(valid.max()) < FAR_M
        fy = rig.calibration.cameras["left"].camera_matrix[1, 1]
        expected = 2.0 * fy / (47.5 - 24.0)
        assert np.median(depth[-1]) == pytest.approx(expected, rel=0.05)
    finally:
        scene.close()


def test_poses_keep_clear_of_obstacles() -> None:
    scene = build_scene("forest", 2)
    try:
        poses = flight_poses(scene, 20, np.random.default_rng(0), clearance_m=0.6)
        foot = np.array(scene.footprint)
        for pos, _yaw, _pitch in poses:
            gap = np.hypot(foot[:, 0] - pos[0], foot[:, 1] - pos[1]) - foot[:, 2]
            assert gap.min() >= 0.6
            assert 0.8 <= pos[2] <= 4.5
    finally:
        scene.close()


def test_unknown_style_is_named() -> None:
    with pytest.raises(TrainConfigError, match="moon"):
        build_scene("moon", 0)


def test_varied_worlds_differ_and_stay_clear_of_the_unseen_sets() -> None:
    from depthtrain.scenes import STYLES, varied_spec

    specs = [varied_spec(np.random.default_rng([s, 4])) for s in range(40)]
    unseen = STYLES["unseen_texture"], STYLES["unseen_objects"]
    for sp in specs:
        assert sp.texture not in {u.texture for u in unseen} | {"noise"}
        assert sp.ground_texture not in {u.ground_texture for u in unseen}
        assert set(sp.obstacles) <= {"cylinder", "box"}
        assert sp.rig == STYLES["forest"].rig == "sim"
        assert 0.0 < sp.radius_m[0] < sp.radius_m[1] <= 1.0
    assert len({sp.texture for sp in specs}) >= 4 and len({sp.ground_texture for sp in specs}) >= 4
    assert len({sp.light.direction_enu for sp in specs}) == len(specs)
    a = render_set(["varied"], [8], 1, 64, 48, seed=1, name="a")
    b = render_set(["varied"], [8], 1, 64, 48, seed=1, name="b")
    c = render_set(["varied"], [9], 1, 64, 48, seed=1, name="c")
    assert np.array_equal(a.rgb, b.rgb) and not np.array_equal(a.rgb, c.rgb)


def test_a_new_style_does_not_move_the_existing_worlds() -> None:
    from depthtrain.scenes import _STYLE_STREAM

    # the test sets and the shipped weights' data were drawn with these streams (sorted names)
    assert {k: v for k, v in _STYLE_STREAM.items() if k != "varied"} == {
        "forest": 0, "unseen_objects": 1, "unseen_texture": 2, "urban": 3}


def test_the_styles_see_through_vehicle_rig_presets_at_the_body_origin() -> None:
    from depthtrain.scenes import STYLES

    assert {name: spec.rig for name, spec in STYLES.items()} == {
        "forest": "sim", "urban": "sim", "unseen_texture": "sim", "unseen_objects": "flight", "varied": "sim"}
    for preset, hfov, yaw in (("sim", 82.0, 15.0), ("flight", 110.0, 25.0)):
        rig = procedural_rig(preset, 160, 120)
        assert (rig.preset.hfov_deg, rig.preset.yaw_deg, rig.preset.baseline_m) == (hfov, yaw, 0.10)
        assert (rig.preset.near_m, rig.preset.far_m, rig.camera_model) == (NEAR_M, FAR_M, "pybullet")
        for name, side in (("left", 1.0), ("right", -1.0)):
            assert rig.calibration.cameras[name].T_body_camera[:3, 3].tolist() == [0.0, side * 0.05, 0.0]
    with pytest.raises(Exception, match="moon"):
        procedural_rig("moon", 160, 120)
