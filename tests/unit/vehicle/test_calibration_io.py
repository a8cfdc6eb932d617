"""Rig files (vehicle.calibration_io): Kalibr camchain, ROS camera_calibration pair, the stack's
calibration and rig geometries, read into the rig the harness renders."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from vehicle.calibration_io import load_rig_file, place_pair
from vehicle.errors import ConfigError
from vehicle.rig import RigConfig, build_calibration, load_rig_preset

CAL = Path(__file__).resolve().parents[3] / "fixtures" / "vehicle" / "calibrations"
KALIBR = CAL / "flight_fisheye_kalibr.yaml"
ROS = CAL / "ros_pair" / "pair.yaml"


def _poses_equal(a: np.ndarray, b: np.ndarray) -> bool:
    return bool(np.allclose(a, b, atol=1e-8))


def test_kalibr_camchain_is_the_flight_rig_with_fisheye_lenses() -> None:
    rig = load_rig_file(KALIBR)
    ref = build_calibration(load_rig_preset("flight"), 160, 120)
    assert (rig.image_width, rig.image_height) == (160, 120)
    for n in ("left", "right"):
        c = rig.cameras[n]
        assert c.distortion_model == "equidistant" and list(c.distortion) == [0.015, -0.005, 0.0, 0.0]
        assert _poses_equal(c.T_body_camera, ref.cameras[n].T_body_camera)
        assert c.hfov_deg == pytest.approx(110.0, abs=1e-4)


def test_kalibr_with_the_cameras_swapped_gives_the_same_left_and_right(tmp_path: Path) -> None:
    d = yaml.safe_load(KALIBR.read_text())
    t = np.array(d["cam1"]["T_cn_cnm1"])
    d["cam0"], d["cam1"] = d["cam1"], {**d["cam0"], "T_cn_cnm1": np.linalg.inv(t).tolist()}
    del d["cam0"]["T_cn_cnm1"]
    (tmp_path / "swapped.yaml").write_text(yaml.safe_dump(d))
    a, b = load_rig_file(KALIBR), load_rig_file(tmp_path / "swapped.yaml")
    for n in ("left", "right"):
        assert _poses_equal(a.cameras[n].T_body_camera, b.cameras[n].T_body_camera)


def test_ros_pair_is_the_sim_rig_pose_with_plumb_bob_lenses() -> None:
    rig = load_rig_file(ROS)
    ref = build_calibration(load_rig_preset("sim"), 160, 120)
    assert rig.rig_name == "sim_plumb_bob"
    for n in ("left", "right"):
        c = rig.cameras[n]
        assert c.distortion_model == "plumb_bob" and c.distortion[0] == -0.12
        assert c.camera_matrix[0, 2] == 79.8 and c.camera_matrix[1, 2] == 59.3
        assert _poses_equal(c.T_body_camera, ref.cameras[n].T_body_camera)
        assert 80.0 < c.hfov_deg < 110.0  # barrel distortion: wider than the 84 px pinhole's 87 deg
        assert c.hfov_deg > math.degrees(2 * math.atan(80 / 84.0))


def test_stack_calibration_round_trips_and_rescales(tmp_path: Path) -> None:
    rig = load_rig_file(KALIBR)
    rig.to_yaml(tmp_path / "rig.yaml")
    back = load_rig_file(tmp_path / "rig.yaml")
    for n in ("left", "right"):
        a, b = rig.cameras[n], back.cameras[n]
        assert np.array_equal(a.camera_matrix, b.camera_matrix) and np.array_equal(a.distortion, b.distortion)
        assert a.distortion_model == b.distortion_model == "equidistant"
    big = load_rig_file(tmp_path / "rig.yaml", width=320, height=240)
    k = big.cameras["left"].camera_matrix
    assert (big.image_width, big.image_height) == (320, 240)
    assert k[0, 0] == pytest.approx(2 * 82.548787) and k[0, 2] == pytest.approx(159.5)
    assert big.cameras["left"].hfov_deg == pytest.approx(110.0, abs=1e-4)


def test_rig_geometry_file_is_a_preset(tmp_path: Path) -> None:
    f = tmp_path / "my_rig.yaml"
    f.write_text(yaml.safe_dump({"name": "mine", "hfov_deg": 90.0, "total_hfov_deg": 140.0, "baseline_m": 0.2}))
    rig = load_rig_file(f, width=320, height=240)
    ref = build_calibration(load_rig_preset(f), 320, 240)
    assert _poses_equal(rig.cameras["left"].T_body_camera, ref.cameras["left"].T_body_camera)
    sim_rig = RigConfig(file=str(f), width=320, height=240).build()
    assert sim_rig.lens == {} and sim_rig.width == 320 and sim_rig.preset.baseline_m == pytest.approx(0.2)


@pytest.mark.parametrize(("content", "message"), [
    ({"foo": 1}, "not a rig file: expected a rig geometry"),
    ({"cam0": {"camera_model": "omni", "intrinsics": [1, 1, 1, 1], "distortion_model": "radtan",
               "resolution": [160, 120]}, "cam1": {}}, "cam0.camera_model"),
    ({"cam0": {"camera_model": "pinhole", "intrinsics": [80, 80, 79.5, 59.5], "distortion_model": "radtan",
               "distortion_coeffs": [0.1, 0.0, 0.0], "resolution": [160, 120]},
      "cam1": {"camera_model": "pinhole", "intrinsics": [80, 80, 79.5, 59.5], "distortion_model": "radtan",
               "distortion_coeffs": [0, 0, 0, 0], "resolution": [160, 120], "T_cn_cnm1": np.eye(4).tolist()}},
     "cam0.distortion_coeffs: radtan needs 4 or 5 coefficients"),
    ({"cam0": {"camera_model": "pinhole", "intrinsics": [80, 80, 79.5, 59.5], "distortion_model": "none",
               "resolution": [160, 120]},
      "cam1": {"camera_model": "pinhole", "intrinsics": [80, 80, 79.5, 59.5], "distortion_model": "none",
               "resolution": [160, 120]}}, "cam1.T_cn_cnm1: missing"),
    ({"left": "nope.yaml", "right": "nope.yaml", "extrinsics": {"R": np.eye(3).ravel().tolist(), "T": [-0.1, 0, 0]}},
     "left: .*nope.yaml: no such file"),
    ({"left": "l.yaml", "right": "l.yaml", "extrinsics": {"R": [1, 0, 0], "T": [-0.1, 0, 0]}},
     "extrinsics.R: expected 3x3 finite numbers"),
    ({"left": "l.yaml", "right": "l.yaml", "extrinsics": {"R": np.eye(3).ravel().tolist(), "T": [-0.1, 0, 0]},
      "baseline": 1}, "baseline: unknown key"),
])
def test_errors_name_the_file_and_the_key(tmp_path: Path, content: dict, message: str) -> None:
    (tmp_path / "l.yaml").write_text((CAL / "ros_pair" / "left.yaml").read_text())
    f = tmp_path / "rig.yaml"
    f.write_text(yaml.safe_dump(content))
    with pytest.raises(ConfigError, match=re.escape(str(f)) + ".*" + message):
        load_rig_file(f)


def test_ros_camera_with_a_bad_model_names_its_own_file(tmp_path: Path) -> None:
    d = yaml.safe_load((CAL / "ros_pair" / "left.yaml").read_text())
    (tmp_path / "l.yaml").write_text(yaml.safe_dump({**d, "distortion_model": "rational_polynomial"}))
    (tmp_path / "r.yaml").write_text(yaml.safe_dump(d))
    f = tmp_path / "pair.yaml"
    f.write_text(yaml.safe_dump({"left": "l.yaml", "right": "r.yaml",
                                 "extrinsics": {"R": np.eye(3).ravel().tolist(), "T": [-0.1, 0, 0]}}))
    with pytest.raises(ConfigError, match=re.escape(f"{tmp_path / 'l.yaml'}: distortion_model")):
        load_rig_file(f)


def _rot(rv: tuple[float, float, float]) -> np.ndarray:
    import cv2

    r, _ = cv2.Rodrigues(np.asarray(rv, dtype=np.float64))
    return np.asarray(r)


@given(rx=st.floats(-0.3, 0.3), ry=st.floats(-0.9, 0.9), rz=st.floats(-0.3, 0.3),
       tx=st.floats(-0.3, -0.02), ty=st.floats(-0.02, 0.02), tz=st.floats(-0.05, 0.05),
       pitch=st.floats(-20.0, 20.0))
@settings(max_examples=50, deadline=None)
def test_placed_pair_keeps_the_relative_pose(rx: float, ry: float, rz: float, tx: float, ty: float, tz: float,
                                             pitch: float) -> None:
    """Whatever the calibrated relative pose, the body placement reproduces it exactly, puts the
    midpoint at the mount, and points the mean optical axis ahead (tilted by pitch)."""
    r, t = _rot((rx, ry, rz)), np.array([tx, ty, tz])
    mount = (0.1, 0.01, -0.03)
    t_bl, t_br = place_pair(r, t, mount, pitch)
    rel = np.linalg.inv(t_br) @ t_bl  # x_right = R x_left + T
    assert np.allclose(rel[:3, :3], r, atol=1e-9) and np.allclose(rel[:3, 3], t, atol=1e-9)
    assert np.allclose((t_bl[:3, 3] + t_br[:3, 3]) / 2, mount, atol=1e-12)
    axis = t_bl[:3, 2] + t_br[:3, 2]
    assert abs(axis[1]) < 1e-9  # no mean yaw
    assert math.degrees(math.atan2(-axis[2], axis[0])) == pytest.approx(pitch, abs=1e-6)
    base = t_br[:3, 3] - t_bl[:3, 3]  # level: only along the mean axis and body -y
    assert base[1] < 0 and abs(float(base @ np.cross(axis / np.linalg.norm(axis), [0.0, 1.0, 0.0]))) < 1e-9


def test_opencv_filestorage_cameras_and_extrinsics(tmp_path: Path) -> None:
    """Camera files and extrinsics as OpenCV writes them (cv2.FileStorage, !!opencv-matrix)
    give the same rig as the ROS files with the same numbers."""
    import cv2

    ros = yaml.safe_load((CAL / "ros_pair" / "left.yaml").read_text())
    pair = yaml.safe_load(ROS.read_text())
    for side in ("left", "right"):
        fs = cv2.FileStorage(str(tmp_path / f"{side}.yml"), cv2.FILE_STORAGE_WRITE)
        fs.write("image_width", ros["image_width"])
        fs.write("image_height", ros["image_height"])
        fs.write("camera_matrix", np.asarray(ros["camera_matrix"]["data"], dtype=np.float64).reshape(3, 3))
        fs.write("distortion_coefficients", np.asarray(ros["distortion_coefficients"]["data"]).reshape(1, 5))
        fs.release()
    fs = cv2.FileStorage(str(tmp_path / "extrinsics.yml"), cv2.FILE_STORAGE_WRITE)
    fs.write("R", np.asarray(pair["extrinsics"]["R"], dtype=np.float64).reshape(3, 3))
    fs.write("T", np.asarray(pair["extrinsics"]["T"], dtype=np.float64).reshape(3, 1))
    fs.release()
    assert "!!opencv-matrix" in (tmp_path / "left.yml").read_text()
    f = tmp_path / "pair.yaml"
    f.write_text(yaml.safe_dump({"name": "cv", "left": "left.yml", "right": "right.yml", "extrinsics": "extrinsics.yml"}))
    a, b = load_rig_file(f), load_rig_file(ROS)
    for n in ("left", "right"):
        assert np.allclose(a.cameras[n].camera_matrix, b.cameras[n].camera_matrix)
        assert np.allclose(a.cameras[n].distortion, b.cameras[n].distortion)
        assert _poses_equal(a.cameras[n].T_body_camera, b.cameras[n].T_body_camera)
    f.write_text(yaml.safe_dump({"left": "left.yml", "right": "right.yml", "extrinsics": "gone.yml"}))
    with pytest.raises(ConfigError, match=re.escape(f"{f}: extrinsics: {tmp_path / 'gone.yml'}: no such file")):
        load_rig_file(f)
