from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from vehicle.errors import ConfigError
from vehicle.rig import RigCalibration, build_calibration, depth_buffer_to_z, load_rig_preset
from vehicle.sim import Simulation


@pytest.mark.parametrize(("name", "hfov", "total", "yaw"), [("sim", 82.0, 112.0, 15.0), ("flight", 110.0, 160.0, 25.0)])
def test_presets(name: str, hfov: float, total: float, yaw: float) -> None:
    pr = load_rig_preset(name)
    assert (pr.hfov_deg, pr.total_hfov_deg, pr.yaw_deg) == (hfov, total, yaw)
    cal = build_calibration(pr, 320, 240)
    left, right = cal.cameras["left"].T_body_camera, cal.cameras["right"].T_body_camera
    # Optical axes (third column) yawed outward: left toward +y, right toward -y.
    assert math.degrees(math.atan2(left[1, 2], left[0, 2])) == pytest.approx(yaw)
    assert math.degrees(math.atan2(right[1, 2], right[0, 2])) == pytest.approx(-yaw)
    assert left[1, 3] - right[1, 3] == pytest.approx(pr.baseline_m)
    k = cal.cameras["left"].camera_matrix
    assert 2 * math.degrees(math.atan(160 / k[0, 0])) == pytest.approx(hfov)
    assert (k[0, 2], k[1, 2]) == (159.5, 119.5)


def test_calibration_file_format_round_trips(tmp_path: Path, open_sim: Simulation) -> None:
    f = open_sim.rig.calibration.to_yaml(tmp_path / "rig.yaml")
    d = yaml.safe_load(f.read_text())
    assert d["rig_name"] == "sim" and d["depth_kind"] == "z"
    assert (d["image_width"], d["image_height"]) == (320, 240)
    cam = d["cameras"]["left"]
    assert cam["camera_matrix"]["rows"] == 3 and len(cam["camera_matrix"]["data"]) == 9
    assert cam["distortion_model"] == "plumb_bob" and cam["distortion_coefficients"]["data"] == [0.0] * 5
    assert cam["hfov_deg"] == 82.0 and len(cam["T_body_camera"]["data"]) == 16
    back = RigCalibration.from_yaml(f)
    assert np.allclose(back.cameras["right"].T_body_camera, open_sim.rig.calibration.cameras["right"].T_body_camera)


def test_bad_calibration_file_is_named(tmp_path: Path) -> None:
    f = tmp_path / "bad.yaml"
    f.write_text("rig_name: x\n")
    with pytest.raises(ConfigError, match="bad.yaml"):
        RigCalibration.from_yaml(f)


def test_depth_buffer_formula() -> None:
    near, far = 0.05, 60.0
    z = np.array([0.05, 1.0, 10.0, 59.0])
    d = (far / (far - near)) * (1 - near / z)  # OpenGL depth buffer value of a point at z
    assert np.allclose(depth_buffer_to_z(d, near, far), z, rtol=1e-5)


def test_render_shapes_and_types(open_sim: Simulation) -> None:
    f = open_sim.rig.render(open_sim)
    assert f.left.rgb.shape == (240, 320, 3) and f.left.rgb.dtype == np.uint8
    assert f.right.depth.shape == (240, 320) and f.right.depth.dtype == np.float32
    assert f.left.camera_id == 0 and f.right.camera_id == 1 and f.time_ns == open_sim.time_ns
    # Ground in the lower half is textured (stereo needs contrast); sky reads far.
    assert f.left.rgb[200:, :, 1].std() > 5
    assert np.all(f.left.depth[:5] == pytest.approx(open_sim.rig.preset.far_m, rel=1e-3))
