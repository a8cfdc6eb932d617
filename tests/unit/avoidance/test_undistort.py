"""The stack's undistortion (avoidance.undistort): distorted calibrations -> pinhole images."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from avoidance.calibration import (
    CameraCalibration,
    Matrix,
    RigCalibration,
    load_calibration,
    undistort_points,
)
from avoidance.camera.base import ENC_DEPTH32F, ENC_RGB8, FrameSet, Image
from avoidance.errors import CalibrationError
from avoidance.undistort import Undistorter, pinhole_camera

FISHEYE = {"distortion_model": "equidistant", "coeffs": [0.015, -0.005, 0.0, 0.0], "f": 82.548787}


def _rig(model: str = "plumb_bob", coeffs: list[float] | None = None, f: float = 84.0) -> RigCalibration:
    base = RigCalibration.symmetric(160, 120, 82.0, 15.0, 0.1)
    k = np.array([[f, 0.0, 79.5], [0.0, f, 59.5], [0.0, 0.0, 1.0]])
    d = np.asarray(coeffs if coeffs is not None else [0.0] * 5, dtype=float).reshape(1, -1)
    cams = {n: c.model_copy(update={"camera_matrix": Matrix.of(k), "distortion_model": model,
                                    "distortion_coefficients": Matrix.of(d)}) for n, c in base.cameras.items()}
    return base.model_copy(update={"cameras": cams})


def test_a_pinhole_rig_is_left_alone() -> None:
    """No distortion: nothing is computed per frame, the source and the images are the same objects."""
    rig = RigCalibration.symmetric(160, 120)
    und = Undistorter(rig)
    assert not und.active and und.pinhole is rig

    class Src:
        def read(self, timeout_s: float) -> FrameSet | None:
            return None

        def ack(self, fs: FrameSet, answered: bool) -> None:
            return None

        def close(self) -> None:
            return None

    src = Src()
    assert und.wrap(src) is src
    img = np.zeros((120, 160, 3), np.uint8)
    assert und.rgb(0, img) is img


@pytest.mark.parametrize("lens", ["plumb_bob", "equidistant"])
def test_pinhole_pixels_look_along_the_lens_rays(lens: str) -> None:
    """Each pixel of the pinhole image takes the distorted pixel whose undistorted ray is its own,
    every one of them inside the distorted image, and the horizontal view is kept."""
    rig = _rig("equidistant", FISHEYE["coeffs"], FISHEYE["f"]) if lens == "equidistant" \
        else _rig("plumb_bob", [-0.12, 0.02, 0.0004, -0.0003, 0.0])
    und = Undistorter(rig)
    assert und.active
    src, pin = rig.camera(0), und.pinhole.camera(0)
    assert pin.is_pinhole and np.array_equal(pin.T_body_camera.array(), src.T_body_camera.array())
    mx, my = und._map(0, 160, 120)
    assert mx.min() >= -0.5 and mx.max() <= 159.5 and my.min() >= -0.5 and my.max() <= 119.5
    ys, xs = np.mgrid[0:120:7, 0:160:9]
    q = np.stack([mx[ys, xs].ravel(), my[ys, xs].ravel()], 1).reshape(-1, 1, 2).astype(np.float64)
    rays = undistort_points(src, q)
    k = pin.K
    want = np.stack([(xs.ravel() - k[0, 2]) / k[0, 0], (ys.ravel() - k[1, 2]) / k[1, 1]], 1)
    assert np.max(np.abs(rays - want)) < 2e-3
    # the lens's horizontal view on the principal row is kept (within one pixel)
    assert pin.hfov_deg >= src.hfov_deg - 1.2 if src.hfov_deg < 170 else True
    edge = undistort_points(src, np.array([[[0.0, 59.5]], [[159.0, 59.5]]]))
    assert (0.0 - k[0, 2]) / k[0, 0] == pytest.approx(edge[0, 0], rel=1e-3)
    assert (159.0 - k[0, 2]) / k[0, 0] == pytest.approx(edge[1, 0], rel=1e-3)


def test_frame_sets_come_undistorted_at_the_pinhole_size() -> None:
    rig = _rig("equidistant", FISHEYE["coeffs"], FISHEYE["f"])
    und = Undistorter(rig)
    rgb = np.random.default_rng(0).integers(0, 255, (120, 160, 3), dtype=np.uint8)
    depth = np.full((120, 160), 4.0, np.float32)
    fs = FrameSet(seq=3)
    fs.add(Image(0, 3, 10, ENC_RGB8, rgb))
    fs.add(Image(0, 3, 10, ENC_DEPTH32F, depth))
    out = und.frame(fs)
    assert out is fs and out.rgb[0].data.shape == (120, 160, 3) and out.rgb[0].data is not rgb
    assert np.all(out.depth[0].data == 4.0)  # nearest: a constant depth stays exact
    assert out.rgb[0].capture_time_ns == 10 and out.seq == 3
    # a frame at twice the calibration's resolution is undistorted onto the calibration's grid
    big = np.zeros((240, 320, 3), np.uint8)
    assert und.rgb(1, big).shape == (120, 160, 3)


@given(k1=st.floats(-0.15, -0.005), k2=st.floats(0.0, 0.02))
@settings(max_examples=25, deadline=None)
def test_barrel_lenses_lose_no_side_of_the_view(k1: float, k2: float) -> None:
    """Barrel distortion (the radial factor falls with the radius out to the corners, r < 1 at
    f = 120 px): the pinhole image reaches the lens's view at the ends of the principal row and column."""
    assume(k1 + 2.0 * k2 < 0.0)
    cam = _rig("plumb_bob", [k1, k2, 0.0, 0.0, 0.0], f=120.0).camera(0)
    pin = pinhole_camera(cam, 160, 120)
    edge = undistort_points(cam, np.array([[[0.0, 59.5]], [[159.0, 59.5]], [[79.5, 0.0]], [[79.5, 119.0]]]))
    k = pin.K
    assert (0.0 - k[0, 2]) / k[0, 0] == pytest.approx(edge[0, 0], rel=1e-4)  # rows 59, 60 vs 59.5
    assert (119.0 - k[1, 2]) / k[1, 1] == pytest.approx(edge[3, 1], rel=1e-4)


def test_calibration_file_with_the_wrong_number_of_coefficients_names_the_key(tmp_path: Path) -> None:
    rig = _rig("equidistant", FISHEYE["coeffs"], FISHEYE["f"])
    rig.to_yaml(tmp_path / "ok.yaml")
    assert load_calibration(tmp_path / "ok.yaml").camera(0).distortion_model == "equidistant"
    d = yaml.safe_load((tmp_path / "ok.yaml").read_text())
    d["cameras"]["left"]["distortion_coefficients"] = {"rows": 1, "cols": 5, "data": [0.0] * 5}
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump(d))
    with pytest.raises(CalibrationError, match=re.escape(f"{tmp_path / 'bad.yaml'}: cameras.left: ")
                       + ".*equidistant has 4 coefficients, got 5"):
        load_calibration(tmp_path / "bad.yaml")
    d["cameras"]["left"]["distortion_model"] = "kannala"
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump(d))
    with pytest.raises(CalibrationError, match="cameras.left.distortion_model"):
        load_calibration(tmp_path / "bad.yaml")


def test_undistortion_that_cannot_hold_a_view_is_refused() -> None:
    cam: CameraCalibration = _rig("plumb_bob", [-0.9, 0.0, 0.0, 0.0, 0.0], f=60.0).camera(0)
    with pytest.raises(CalibrationError, match="camera left: its distortion cannot be undistorted"):
        pinhole_camera(cam, 160, 120, "left")
