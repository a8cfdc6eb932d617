"""Harness (vehicle/-rendered) splits: disjoint seeds, deterministic rendering, cached sets."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from depthtrain.errors import DatasetError
from depthtrain.harness_data import (
    HARNESS_PEOPLE_SEED0,
    HARNESS_PEOPLE_WORLDS,
    HARNESS_TEST_SEEDS,
    HARNESS_TRAIN_SEED0,
    HARNESS_TRAIN_WORLDS,
    HARNESS_UNSEEN_SEEDS,
    HARNESS_UNSEEN_WORLDS,
    HARNESS_VAL_SEED0,
    HARNESS_WORLDS,
    cached_harness_set,
    harness_train_seeds,
    harness_world,
    render_harness_set,
)


def test_train_val_seeds_disjoint_from_test() -> None:
    train = set(harness_train_seeds(240, HARNESS_TRAIN_SEED0))
    val = set(harness_train_seeds(12, HARNESS_VAL_SEED0))
    held_out = set(HARNESS_TEST_SEEDS) | set(HARNESS_UNSEEN_SEEDS)
    assert not train & val and not train & held_out and not val & held_out
    assert not set(HARNESS_UNSEEN_WORLDS) & set(HARNESS_TRAIN_WORLDS)
    assert set(HARNESS_WORLDS) <= set(HARNESS_TRAIN_WORLDS)


def test_seed_clash_named() -> None:
    with pytest.raises(DatasetError, match="overlap"):
        harness_train_seeds(4, HARNESS_TEST_SEEDS[0])


def test_render_dense_variant_deterministic(tmp_path: Path) -> None:
    a = render_harness_set(["forest_25_dense"], [HARNESS_TRAIN_SEED0], 1, "160x120")
    assert a.rgb.shape == (2, 120, 160, 3) and a.depth.dtype == np.float32
    assert sorted(a.camera.tolist()) == [0, 1] and np.all(a.pair == 0)
    valid = a.depth[a.depth > 0]
    assert valid.size > 0 and float(valid.min()) > 0.1
    p = cached_harness_set(tmp_path / "h.npz", ["forest_25_dense"], [HARNESS_TRAIN_SEED0], 1,
                           "160x120", log=lambda _m: None)
    from depthtrain.data import DepthSet

    b = DepthSet.load(p)
    assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.depth, b.depth)


def test_varied_presets_never_include_the_unseen_ones() -> None:
    from depthtrain.harness_data import _VARIANTS, HARNESS_UNSEEN_WORLDS, HARNESS_VARIED_WORLDS

    assert not set(HARNESS_VARIED_WORLDS) & set(HARNESS_UNSEEN_WORLDS)
    assert all("texture" not in over for _, over in _VARIANTS.values())
    # the low-texture walls are never a base; the moving preset only for the people variants,
    # whose people look different (texture, radius, height): see the next test
    bases = {name: base for name, (base, _) in _VARIANTS.items()}
    assert "walls_low_texture" not in bases.values()
    assert {n for n, b in bases.items() if b in HARNESS_UNSEEN_WORLDS} == set(HARNESS_PEOPLE_WORLDS)


def test_people_variants_dress_people_unlike_the_moving_preset() -> None:
    from vehicle.worlds import generate_world

    moving = [o for o in generate_world("moving", HARNESS_PEOPLE_SEED0).obstacles if o.role == "person"]
    assert moving and {o.texture for o in moving} == {"cloth"}
    seen: set[str] = set()
    for name in HARNESS_PEOPLE_WORLDS:
        people = [o for o in harness_world(name, HARNESS_PEOPLE_SEED0).obstacles if o.role == "person"]
        assert len(people) >= len(moving)
        assert "cloth" not in {o.texture for o in people}
        assert {(o.radius_m, o.height_m) for o in people}.isdisjoint({(o.radius_m, o.height_m) for o in moving})
        seen |= {o.texture for o in people}
    assert seen == {"bark", "wall"}
    with pytest.raises(DatasetError, match="validation"):
        harness_train_seeds(HARNESS_VAL_SEED0 - HARNESS_PEOPLE_SEED0 + 1, HARNESS_PEOPLE_SEED0)


def test_person_blobs_are_the_pixels_the_people_brought_nearer() -> None:
    from depthtrain.people_eval import person_blobs

    without = np.full((20, 30), 9.0, dtype=np.float32)
    without[:, :5] = 0.0  # sky
    with_people = without.copy()
    with_people[5:15, 10:14] = 4.0  # a person in front of the background
    with_people[2:8, 2:6] = 3.0  # one against the sky
    with_people[18, 25] = 2.0  # one pixel: too small to be a blob
    blobs = person_blobs(with_people, without, min_px=4)
    assert sorted(int(b.sum()) for b in blobs) == [24, 40]
    assert not person_blobs(without, without)


def test_flight_rig_views_differ_from_the_sim_rigs_and_keep_off_the_validation_seeds(
        tmp_path: Path) -> None:
    from depthtrain.harness_data import HARNESS_FLIGHT_SEED0

    seeds = harness_train_seeds(1, HARNESS_FLIGHT_SEED0)
    sim = render_harness_set(["forest_25"], seeds, 1, "160x120")
    p = cached_harness_set(tmp_path / "f.npz", ["forest_25"], seeds, 1, "160x120",
                           log=lambda _m: None, rig_preset="flight")
    from depthtrain.data import DepthSet

    fl = DepthSet.load(p)
    assert fl.rgb.shape == sim.rgb.shape == (2, 120, 160, 3)
    # the same pose through 110 deg cameras instead of 82 deg: other pixels
    assert not np.array_equal(fl.rgb, sim.rgb)
    with pytest.raises(DatasetError, match="validation"):
        harness_train_seeds(HARNESS_VAL_SEED0 - HARNESS_FLIGHT_SEED0 + 1, HARNESS_FLIGHT_SEED0)


def test_extra_splits_that_clash_are_refused_before_anything_is_rendered(tmp_path: Path,
                                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    import depthtrain.harness_data as hd
    from depthtrain.cli import harness_training_data
    from depthtrain.data import DepthSet

    def no_render(*_a: object, **_k: object) -> None:
        raise AssertionError("rendered before the seed check")

    monkeypatch.setattr(hd, "cached_harness_set", no_render)
    empty = DepthSet.load(cached_harness_set(tmp_path / "e.npz", ["forest_25"], [HARNESS_TRAIN_SEED0], 1,
                                             "160x120", log=lambda _m: None))
    from depthtrain.harness_data import HARNESS_FLIGHT_SEED0
    too_many = HARNESS_PEOPLE_SEED0 - HARNESS_FLIGHT_SEED0 + 1
    with pytest.raises(DatasetError, match="--harness-flight-worlds .* people world seeds"):
        harness_training_data(tmp_path, empty, 1, 1, 0.0, 0, flight_worlds=too_many, people_worlds=1)
    with pytest.raises(DatasetError, match="--harness-worlds .* flight-rig world seeds"):
        harness_training_data(tmp_path, empty, HARNESS_FLIGHT_SEED0 - HARNESS_TRAIN_SEED0 + 1, 1, 0.0, 0,
                              flight_worlds=1)


def test_close_poses_look_at_an_obstacle_from_near_and_keep_clear() -> None:
    import math
    from typing import Any

    from depthtrain.harness_data import (
        CLOSE_ROLES,
        HARNESS_CLOSE_SEED0,
        _place,
        close_poses,
        harness_poses,
    )
    from vehicle.rig import RigConfig
    from vehicle.sim import SimConfig, Simulation

    world: Any = harness_world("obstacles3d", HARNESS_CLOSE_SEED0)
    targets = [o for o in world.obstacles if o.role in CLOSE_ROLES]
    cfg = SimConfig(rig=RigConfig(preset="sim", resolution="160x120"))
    with Simulation(cfg, world, seed=HARNESS_CLOSE_SEED0) as sim:
        line = harness_poses(sim, world, 6, np.random.default_rng(3))
        poses = close_poses(sim, world, 6, np.random.default_rng(3))
        assert len(poses) == 6
        for p in poses:
            _place(sim, p)
            assert sim.min_clearance_m() >= 0.35

    def nearest(p: Any) -> float:
        """Distance from the pose to the nearest beam, slab, post, box or wall footprint (bound)."""
        x, y = p.position_enu_m[0], p.position_enu_m[1]
        return min(math.hypot(o.position_enu_m[0] - x, o.position_enu_m[1] - y) - 0.5 * max(o.size_m[:2])
                   for o in targets)

    # each close pose is within 3 m of one; the poses along the start-goal line are farther
    assert all(nearest(p) <= 3.0 for p in poses)
    assert np.median([nearest(p) for p in poses]) < np.median([nearest(p) for p in line])


def test_close_split_keeps_off_the_validation_seeds_and_is_deterministic() -> None:
    from depthtrain.harness_data import HARNESS_CLOSE_SEED0, HARNESS_CLOSE_WORLDS

    assert HARNESS_PEOPLE_SEED0 + 120 <= HARNESS_CLOSE_SEED0 < HARNESS_VAL_SEED0
    assert not set(HARNESS_CLOSE_WORLDS) & set(HARNESS_UNSEEN_WORLDS)
    with pytest.raises(DatasetError, match="validation"):
        harness_train_seeds(HARNESS_VAL_SEED0 - HARNESS_CLOSE_SEED0 + 1, HARNESS_CLOSE_SEED0)
    a = render_harness_set(["obstacles3d"], [HARNESS_CLOSE_SEED0], 2, "160x120", poses="close")
    b = render_harness_set(["obstacles3d"], [HARNESS_CLOSE_SEED0], 2, "160x120", poses="close")
    assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.depth, b.depth)
    assert a.rgb.shape == (4, 120, 160, 3)


def test_trunk_poses_look_at_a_trunk_from_within_1_5_m_across_the_view() -> None:
    import math
    from typing import Any

    from depthtrain.harness_data import (
        HARNESS_CLOSE_SEED0,
        HARNESS_TRUNK_SEED0,
        HARNESS_TRUNK_WORLDS,
        _place,
        trunk_poses,
    )
    from vehicle.rig import RigConfig
    from vehicle.sim import SimConfig, Simulation

    # its seeds follow the 240 close-up worlds and stay off the validation seeds
    assert HARNESS_CLOSE_SEED0 + 240 <= HARNESS_TRUNK_SEED0 < HARNESS_VAL_SEED0
    assert not set(HARNESS_TRUNK_WORLDS) & set(HARNESS_UNSEEN_WORLDS)
    world: Any = harness_world("forest_25_dense", HARNESS_TRUNK_SEED0)
    trees = [o for o in world.obstacles if o.role == "tree"]
    cfg = SimConfig(rig=RigConfig(preset="sim", resolution="160x120"))
    with Simulation(cfg, world, seed=HARNESS_TRUNK_SEED0) as sim:
        poses = trunk_poses(sim, world, 12, np.random.default_rng(5))
        assert len(poses) == 12
        for p in poses:
            _place(sim, p)
            assert sim.min_clearance_m() >= 0.05
    offs = []
    for p in poses:
        x, y = p.position_enu_m[0], p.position_enu_m[1]
        # the trees whose bark is within 1.5 m; the one aimed at is among them, within 1 rad of the nose
        near = [o for o in trees
                if math.hypot(o.position_enu_m[0] - x, o.position_enu_m[1] - y) - 0.5 * o.size_m[0] <= 1.5 + 1e-6]
        off = [abs((math.atan2(o.position_enu_m[1] - y, o.position_enu_m[0] - x) - p.yaw_rad + math.pi)
                   % (2 * math.pi) - math.pi) for o in near]
        assert off and min(off) <= 1.0 + 1e-6
        offs.append(min(off))
    # not all at the image centre: some land toward the view's edges (56 deg = 0.98 rad)
    assert max(offs) > 0.6
    a = render_harness_set(["forest_25_thin"], [HARNESS_TRUNK_SEED0], 2, "160x120", poses="trunk")
    b = render_harness_set(["forest_25_thin"], [HARNESS_TRUNK_SEED0], 2, "160x120", poses="trunk")
    assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.depth, b.depth)


def test_role_mask_is_the_pixels_the_removed_obstacles_occupied() -> None:
    from depthtrain.role_eval import ROLE_CHECK_SEED0, role_mask

    without = np.full((10, 12), 8.0, dtype=np.float32)
    without[:3] = 0.0  # sky
    with_role = without.copy()
    with_role[1:6, 4:7] = 2.0  # a beam in front of sky and ground
    with_role[8, 0] = 7.97  # within 5 cm: depth noise, not the role
    m = role_mask(with_role, without)
    assert m.sum() == 15 and m[1:6, 4:7].all() and not m[8, 0]
    assert not role_mask(without, without).any()
    assert ROLE_CHECK_SEED0 >= 82_000  # after every training, validation, test and people seed
