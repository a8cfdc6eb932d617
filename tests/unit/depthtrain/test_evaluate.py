"""Table II is measured with the stack config that flies (the file and loader of python -m avoidance)."""

from __future__ import annotations

from pathlib import Path

import pytest

from avoidance.__main__ import apply_overrides, build_parser
from avoidance.calibration import load_calibration
from avoidance.config import StackConfig, load_config
from avoidance.errors import ConfigError
from depthtrain.evaluate import flying_config, refiner_rig
from depthtrain.refinement import StackRefiner
from hil.runner.stack_link import stack_argv


def _flown(config: str | None = None) -> StackConfig:
    """The config ``python -m avoidance`` builds from the command line the harness gives it."""
    argv = stack_argv([], mavlink_port=14540, camera_url="tcp://127.0.0.1:5760", calibration="rig.yaml",
                      goal_ned=(0.0, 21.0), mono="cnn", seed=4, altitude_m=1.5, config=config)
    args = build_parser().parse_args(argv)
    return apply_overrides(load_config(args.config), args)


def test_the_evaluation_refines_with_the_config_that_flies(tmp_path: Path) -> None:
    flown, ev = _flown(), flying_config()
    # everything the refinement reads; only the mission's altitude comes from the command line
    for section in ("mono", "stereo", "superpixels", "refine", "corridor"):
        assert getattr(ev, section) == getattr(flown, section), section
    assert ev.model_copy(update={"avoid": flown.avoid}) == flown
    refiner = StackRefiner(refiner_rig("test_seen", 160, 120, tmp_path), ev)
    assert refiner.pipeline.cfg.refine == flown.refine
    assert refiner.pipeline.filter.cfg == flown.refine
    # the defect this guards against: the code's defaults are not what flies
    assert StackConfig().refine != flown.refine and StackConfig().stereo != flown.stereo


def test_another_config_file_is_followed(tmp_path: Path) -> None:
    p = tmp_path / "c.yaml"
    p.write_text("refine: {max_depth_m: 7.5}\n")
    assert flying_config(p).refine.max_depth_m == 7.5 == _flown(str(p)).refine.max_depth_m


def test_harness_sets_are_refined_with_the_vehicle_calibration(tmp_path: Path) -> None:
    from vehicle.rig import RigConfig

    for res, (w, h) in (("160x120", (160, 120)), ("320x240", (320, 240))):
        rig = refiner_rig("test_harness", w, h, tmp_path)
        flown = RigConfig(preset="sim", resolution=res).build_calibration()  # type: ignore[arg-type]
        flown.to_yaml(tmp_path / f"flown_{w}.yaml")
        assert rig == load_calibration(tmp_path / f"flown_{w}.yaml")


def test_procedural_sets_are_refined_with_their_rig_calibration(tmp_path: Path) -> None:
    from avoidance.calibration import RigCalibration
    from depthtrain.evaluate import rig_for_split

    # the procedural rigs (vehicle/'s sim and flight presets at the body origin) calibrate as the
    # symmetric rig Table II's procedural columns were refined with before they were vehicle/'s
    for split, hfov, yaw in (("test_seen", 82.0, 15.0), ("test_unseen_texture", 82.0, 15.0),
                             ("test_unseen_objects", 110.0, 25.0)):
        for w, h in ((160, 120), (320, 240)):
            got = refiner_rig(split, w, h, tmp_path)
            want = RigCalibration.symmetric(w, h, hfov, yaw, 0.10, name=got.rig_name)
            assert got == want, (split, w)
            assert got.rig_name == rig_for_split(split, w, h).preset.name


def test_overrides_measure_a_proposed_change_and_are_validated() -> None:
    cfg = flying_config(None, ["refine.model=scale", "refine.points=pixels", "refine.max_depth_m=4"])
    assert (cfg.refine.model, cfg.refine.points, cfg.refine.max_depth_m) == ("scale", "pixels", 4.0)
    assert cfg.stereo == flying_config().stereo and cfg.refine.min_r2 == flying_config().refine.min_r2
    with pytest.raises(ConfigError, match="refine.no_such_key"):
        flying_config(None, ["refine.no_such_key=1"])
    with pytest.raises(ConfigError, match="SECTION.KEY=VALUE"):
        flying_config(None, ["model=scale"])
    with pytest.raises(ConfigError, match="needs model: scale"):
        flying_config(None, ["refine.points=pixels", "refine.model=affine"])


def test_the_one_scale_bound_undoes_a_common_scale_only() -> None:
    import numpy as np

    from depthtrain.evaluate import oracle_scale_pair

    rng = np.random.default_rng(0)
    gts = [rng.uniform(1, 30, (12, 16)).astype(np.float32) for _ in range(2)]
    gts[0][0, :4] = 0.0  # invalid pixels count nowhere
    out = oracle_scale_pair(gts, [g / 2.5 for g in gts])
    v = gts[0] > 0
    assert np.allclose(out[0][v], gts[0][v], rtol=1e-5) and np.allclose(out[1], gts[1], rtol=1e-5)
    # different scales per image: one scale for the pair cannot undo both
    out = oracle_scale_pair(gts, [gts[0] / 2.0, gts[1] / 3.0])
    assert not np.allclose(out[0][v], gts[0][v], rtol=0.05)
