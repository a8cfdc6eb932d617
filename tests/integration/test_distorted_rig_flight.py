"""A closed-loop flight on a fisheye rig from a Kalibr camchain: the harness renders through the
lens, hands the stack the distorted calibration, and the stack undistorts before it flies."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from hil.checks import check_collision

pytestmark = [pytest.mark.integration, pytest.mark.slow]

KALIBR = Path(__file__).resolve().parents[2] / "fixtures" / "vehicle" / "calibrations" / "flight_fisheye_kalibr.yaml"


def test_fisheye_rig_from_kalibr_flies_closed_loop(hil_fly):
    r = hil_fly("forest_25x25", seed=4, overrides={"duration_s": 9.0, "rig": {"file": str(KALIBR)}})
    assert r.summary["error"] is None and r.summary["frames_answered"] > 20
    assert check_collision(r.record) == []
    rig = yaml.safe_load((Path(r.out_dir) / "rig.yaml").read_text())  # what the stack was given
    assert rig["cameras"]["left"]["distortion_model"] == "equidistant"
    # the stack flew toward the goal on the undistorted images
    pos = np.asarray(r.record.truth_position_enu)
    goal = np.asarray(r.world.goal_enu_m)[:2]
    assert np.linalg.norm(pos[0, :2] - goal) - np.linalg.norm(pos[-1, :2] - goal) > 2.0
