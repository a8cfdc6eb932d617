"""Scene rendering: deterministic per seed, plausible depth, rig geometry."""

from __future__ import annotations

import numpy as np
import pytest

from depthtrain.errors import TrainConfigError
from depthtrain.generate import render_set
from depthtrain.scenes import FAR_M, RigGeometry, build_scene, flight_poses, render_rig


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
        rig = RigGeometry(width=64, height=48)
        # level camera 2 m above flat ground looking along +x: the bottom image row sees the
        # ground at z-depth = h / tan(angle below the axis)
        (rgb, depth), _ = render_rig(scene, np.array([-20.0, 0.0, 2.0]), np.pi, 0.0, rig)
        assert rgb.dtype == np.uint8 and rgb.shape == (48, 64, 3)
        assert depth.dtype == np.float32 and depth.shape == (48, 64)
        valid = depth[depth > 0]
        assert valid.size > 0 and float(valid.max()) < FAR_M
        fy = (48 / 2) / np.tan(np.radians(rig.vfov_deg) / 2)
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
        assert (sp.hfov_deg, sp.yaw_deg) == (STYLES["forest"].hfov_deg, STYLES["forest"].yaw_deg)
        assert 0.0 < sp.radius_m[0] < sp.radius_m[1] <= 1.0
    assert len({sp.texture for sp in specs}) >= 4 and len({sp.ground_texture for sp in specs}) >= 4
    assert len({sp.light_dir for sp in specs}) == len(specs)
    a = render_set(["varied"], [8], 1, 64, 48, seed=1, name="a")
    b = render_set(["varied"], [8], 1, 64, 48, seed=1, name="b")
    c = render_set(["varied"], [9], 1, 64, 48, seed=1, name="c")
    assert np.array_equal(a.rgb, b.rgb) and not np.array_equal(a.rgb, c.rgb)


def test_a_new_style_does_not_move_the_existing_worlds() -> None:
    from depthtrain.scenes import _STYLE_STREAM

    # the test sets and the shipped weights' data were drawn with these streams (sorted names)
    assert {k: v for k, v in _STYLE_STREAM.items() if k != "varied"} == {
        "forest": 0, "unseen_objects": 1, "unseen_texture": 2, "urban": 3}
