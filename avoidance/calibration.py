"""Rig calibration (docs/interfaces.md, "Rig calibration file") read into a typed model.

Also the per-pixel bearings the avoidance law needs, in ONE angle frame: the body frame.
Bearing convention (used everywhere in the stack):

* ``u`` (azimuth, rad): angle of the pixel's ray about the body z axis, **u < 0 is left**,
  u > 0 is right (measured clockwise seen from above, like a NED heading).
* ``v`` (elevation, rad): **v < 0 is up**, v > 0 is down (like the image y axis).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
import yaml
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, model_validator

from avoidance.configfile import read_yaml, validate_model
from avoidance.errors import CalibrationError

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]

LEFT = 0
RIGHT = 1
CAMERA_NAMES = {LEFT: "left", RIGHT: "right"}
#: coefficients of each distortion model (OpenCV's names: plumb_bob = cv2, equidistant = cv2.fisheye)
N_COEFFS = {"plumb_bob": 5, "equidistant": 4}
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-10)


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Matrix(_Strict):
    rows: int = Field(ge=1)
    cols: int = Field(ge=1)
    data: list[float]

    @model_validator(mode="after")
    def _size(self) -> Matrix:
        if len(self.data) != self.rows * self.cols:
            raise ValueError(f"data has {len(self.data)} values, expected rows*cols = {self.rows * self.cols}")
        if not all(math.isfinite(x) for x in self.data):
            raise ValueError("data has a non-finite value")
        return self

    def array(self) -> F64:
        return np.asarray(self.data, dtype=np.float64).reshape(self.rows, self.cols)

    @classmethod
    def of(cls, a: F64) -> Matrix:
        a = np.atleast_2d(np.asarray(a, dtype=np.float64))
        return cls(rows=a.shape[0], cols=a.shape[1], data=[float(x) for x in a.ravel()])


class CameraCalibration(_Strict):
    camera_matrix: Matrix
    distortion_model: Literal["plumb_bob", "equidistant"] = "plumb_bob"
    distortion_coefficients: Matrix  # plumb_bob: k1, k2, p1, p2, k3; equidistant: k1, k2, k3, k4
    hfov_deg: float = Field(gt=0.0, lt=180.0)
    vfov_deg: float = Field(gt=0.0, lt=180.0)
    T_body_camera: Matrix

    @model_validator(mode="after")
    def _shapes(self) -> CameraCalibration:
        if (self.camera_matrix.rows, self.camera_matrix.cols) != (3, 3):
            raise ValueError("camera_matrix must be 3x3")
        if (self.T_body_camera.rows, self.T_body_camera.cols) != (4, 4):
            raise ValueError("T_body_camera must be 4x4")
        n = N_COEFFS[self.distortion_model]
        if len(self.distortion_coefficients.data) != n:
            raise ValueError(f"distortion_coefficients: {self.distortion_model} has {n} coefficients, "
                             f"got {len(self.distortion_coefficients.data)}")
        r = self.T_body_camera.array()[:3, :3]
        if not np.allclose(r @ r.T, np.eye(3), atol=1e-5):
            raise ValueError("T_body_camera rotation is not orthonormal")
        return self

    @property
    def K(self) -> F64:  # noqa: N802 - the usual name
        return self.camera_matrix.array()

    @property
    def dist(self) -> F64:
        return self.distortion_coefficients.array().ravel()

    @property
    def is_pinhole(self) -> bool:
        """No distortion: plumb_bob with every coefficient zero."""
        return self.distortion_model == "plumb_bob" and not bool(np.any(self.dist != 0.0))

    @property
    def R_body_camera(self) -> F64:  # noqa: N802
        return self.T_body_camera.array()[:3, :3]

    @property
    def t_body_camera(self) -> F64:
        return self.T_body_camera.array()[:3, 3]


class RigCalibration(_Strict):
    rig_name: str
    depth_kind: Literal["z"] = "z"
    image_width: int = Field(gt=0)
    image_height: int = Field(gt=0)
    cameras: dict[Literal["left", "right"], CameraCalibration]

    @model_validator(mode="after")
    def _both(self) -> RigCalibration:
        missing = {"left", "right"} - set(self.cameras)
        if missing:
            raise ValueError(f"cameras: missing {sorted(missing)}")
        return self

    def camera(self, cam_id: int) -> CameraCalibration:
        return self.cameras["left" if cam_id == LEFT else "right"]

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) as OpenCV wants it."""
        return (self.image_width, self.image_height)

    def relative_pose(self) -> tuple[F64, F64]:
        """(R, T) with x_right = R @ x_left + T (OpenCV's stereoRectify convention)."""
        cl, cr = self.camera(LEFT), self.camera(RIGHT)
        r = cr.R_body_camera.T @ cl.R_body_camera
        t = cr.R_body_camera.T @ (cl.t_body_camera - cr.t_body_camera)
        return r, t

    def scaled(self, width: int, height: int) -> RigCalibration:
        """The same rig at another resolution (intrinsics scaled)."""
        sx, sy = width / self.image_width, height / self.image_height
        cams = {}
        for name, c in self.cameras.items():
            k = c.K.copy()
            k[0, :] *= sx
            k[1, :] *= sy
            cams[name] = c.model_copy(update={"camera_matrix": Matrix.of(k)})
        return self.model_copy(update={"image_width": width, "image_height": height, "cameras": cams})

    def to_yaml(self, path: Path | str) -> None:
        Path(path).write_text(yaml.safe_dump(self.model_dump(mode="json"), sort_keys=False))

    @classmethod
    def symmetric(
        cls,
        width: int = 320,
        height: int = 240,
        hfov_deg: float = 82.0,
        yaw_deg: float = 15.0,
        baseline_m: float = 0.12,
        name: str = "synthetic",
    ) -> RigCalibration:
        """A pinhole rig, cameras yawed outward by +-yaw_deg, baseline along body y.

        Used by tests and benchmarks when no rendered rig is at hand.
        """
        fx = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
        k = np.array([[fx, 0.0, (width - 1) / 2.0], [0.0, fx, (height - 1) / 2.0], [0.0, 0.0, 1.0]])
        vfov = 2.0 * math.degrees(math.atan((height / 2.0) / fx))
        # optical (x right, y down, z fwd) -> FLU body, camera looking along body +x
        r_flu_opt = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
        cams = {}
        for nm, sign in (("left", 1.0), ("right", -1.0)):
            a = math.radians(sign * yaw_deg)
            rz = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])
            t = np.eye(4)
            t[:3, :3] = rz @ r_flu_opt
            t[:3, 3] = [0.0, sign * baseline_m / 2.0, 0.0]
            cams[nm] = CameraCalibration(
                camera_matrix=Matrix.of(k),
                distortion_coefficients=Matrix.of(np.zeros((1, 5))),
                hfov_deg=hfov_deg,
                vfov_deg=vfov,
                T_body_camera=Matrix.of(t),
            )
        return cls(rig_name=name, image_width=width, image_height=height, cameras=cams)  # type: ignore[arg-type]


def load_calibration(path: Path | str) -> RigCalibration:
    """Read the rig calibration YAML; errors name the file and the key."""
    p = Path(path)
    return validate_model(RigCalibration, read_yaml(p, CalibrationError), str(p), CalibrationError)


def undistort_points(cam: CameraCalibration, pts: F64) -> F64:
    """Pixels (N, 1, 2) -> normalized undistorted coordinates (N, 2), with the camera's model."""
    if cam.is_pinhole:
        return np.asarray(cv2.undistortPoints(pts, cam.K, cam.dist), dtype=np.float64).reshape(-1, 2)
    if cam.distortion_model == "equidistant":
        out = cv2.fisheye.undistortPoints(pts, cam.K, cam.dist, criteria=_UNDISTORT_CRITERIA)
    else:
        out = cv2.undistortPoints(pts, cam.K, cam.dist, criteria=_UNDISTORT_CRITERIA)
    return np.asarray(out, dtype=np.float64).reshape(-1, 2)


def pixel_rays(cam: CameraCalibration, width: int, height: int) -> F64:
    """Unit-z rays (H, W, 3) in the camera's optical frame, distortion removed."""
    xs, ys = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    pts = np.stack([xs.ravel(), ys.ravel()], axis=1).reshape(-1, 1, 2)
    und = undistort_points(cam, pts)
    rays = np.concatenate([und, np.ones((und.shape[0], 1))], axis=1)
    return rays.reshape(height, width, 3)


def body_bearings(cam: CameraCalibration, width: int, height: int) -> tuple[F32, F32]:
    """Per-pixel body-frame bearings (u, v) in radians; see the module docstring for signs."""
    rays = pixel_rays(cam, width, height) @ cam.R_body_camera.T  # FLU
    fwd, left, up = rays[..., 0], rays[..., 1], rays[..., 2]
    u = np.arctan2(-left, fwd)
    v = np.arctan2(-up, np.hypot(fwd, left))
    return u.astype(np.float32), v.astype(np.float32)


def body_drop_per_depth(cam: CameraCalibration, width: int, height: int) -> F32:
    """Per pixel: how far below the camera (body frame, m) a point lies per metre of z-depth.

    A pixel's point is ``z·ray`` (unit-z ray); its body-frame down component is
    ``−z·(R_body_camera·ray)_up``. Used to tell the ground from obstacles (attitude ignored).
    """
    rays = pixel_rays(cam, width, height) @ cam.R_body_camera.T  # FLU
    return (-rays[..., 2]).astype(np.float32)
