"""A simulated rig from a file: a rig geometry, the stack's calibration, Kalibr or ROS YAML.

:func:`load_rig_file` reads any of these (told apart by their top-level keys) into the
:class:`~vehicle.rig.RigCalibration` the rig renders and the stack reads:

* a rig geometry like ``fixtures/vehicle/rigs/*.yaml`` (``hfov_deg``, ``total_hfov_deg``,
  ``baseline_m``, ...): an ideal symmetric pinhole pair, 160x120 unless ``width``/``height``;
* the stack's own calibration (``cameras: {left, right}``, as the harness writes ``rig.yaml``):
  used as it is, ``T_body_camera`` included;
* a Kalibr camchain (``cam0``, ``cam1``; ``camera_model: pinhole``, ``distortion_model:
  radtan | equidistant | none``, ``intrinsics: [fu, fv, pu, pv]``, ``resolution``, and
  ``cam1.T_cn_cnm1``, the transform from cam0's frame to cam1's);
* a ROS ``camera_calibration`` pair: a small file ``{name, left: LEFT.yaml, right: RIGHT.yaml,
  extrinsics: {R, T}}`` naming one ``camera_calibration`` YAML per camera (``image_width``,
  ``image_height``, ``camera_matrix``, ``distortion_model: plumb_bob | equidistant``,
  ``distortion_coefficients``) and OpenCV ``stereoCalibrate``'s R, T: ``x_right = R x_left + T``
  (metres). The camera files may also be OpenCV FileStorage YAML with the same keys (as
  OpenCV's calibration sample writes them; no ``distortion_model`` reads as plumb_bob), and
  ``extrinsics`` may name a FileStorage file holding ``R`` and ``T`` (as ``stereoCalibrate``'s
  sample writes ``extrinsics.yml``). Relative paths are relative to the pair file.

Kalibr and ROS files hold no body pose. Such a pair is placed on the body so that the mean of
its two optical axes looks along body +x (tilted down by ``pitch_deg``), the baseline is level,
and the midpoint of the two optical centres is at ``mount_position_flu_m`` (default
``(0.12, 0, 0.02)``, like the presets). The left camera is whichever has the other to its right.
Keys beside the ones used are ignored in Kalibr and ROS files (they are other tools' formats);
the stack's calibration and rig geometries reject unknown keys. Every error names the file and
the key.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, field_validator

from vehicle.config import read_yaml, validate_model
from vehicle.errors import ConfigError
from vehicle.lens import N_COEFFS, undistort_pixels
from vehicle.rig import (
    R_FLU_OPTICAL,
    CameraCalibration,
    RigCalibration,
    RigPreset,
    _rot_y,
    build_calibration,
)

F64 = NDArray[np.float64]
DEFAULT_MOUNT_FLU_M = (0.12, 0.0, 0.02)
DEFAULT_SIZE = (160, 120)


class _Foreign(BaseModel):
    """Another tool's format: keys we do not use are ignored."""

    model_config = ConfigDict(extra="ignore", frozen=True)


class KalibrCamera(_Foreign):
    camera_model: Literal["pinhole"] = Field(description="Kalibr's projection model (only pinhole is simulated)")
    intrinsics: tuple[float, float, float, float]
    distortion_model: Literal["radtan", "equidistant", "none"]
    distortion_coeffs: list[float] = Field(default_factory=list)
    resolution: tuple[int, int]
    T_cn_cnm1: list[list[float]] | None = None

    @field_validator("resolution")
    @classmethod
    def _res(cls, v: tuple[int, int]) -> tuple[int, int]:
        if min(v) < 16:
            raise ValueError("resolution [width, height] must be at least 16 px each")
        return v


class KalibrChain(_Foreign):
    cam0: KalibrCamera
    cam1: KalibrCamera


class RosMatrix(_Foreign):
    rows: int = Field(ge=1)
    cols: int = Field(ge=1)
    data: list[float]


class RosCamera(_Foreign):
    image_width: int = Field(ge=16)
    image_height: int = Field(ge=16)
    camera_matrix: RosMatrix
    distortion_model: Literal["plumb_bob", "equidistant"] = "plumb_bob"  # OpenCV files have none
    distortion_coefficients: RosMatrix


class Extrinsics(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    R: list[float] | list[list[float]] = Field(description="3x3 rotation, x_right = R x_left + T")
    T: list[float] = Field(min_length=3, max_length=3, description="metres")


class RosPair(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    name: str = "ros_pair"
    left: str
    right: str
    extrinsics: Extrinsics | str = Field(description="{R, T}, or an OpenCV FileStorage file with R and T")


def _is_opencv_storage(path: Path) -> bool:
    head = path.read_text(errors="replace")[:4096]
    return head.startswith("%YAML:") or "!!opencv-matrix" in head


def _storage_node(node: Any) -> Any:
    if node.isMap() and {"rows", "cols", "data"} <= set(node.keys()):
        m = np.asarray(node.mat(), dtype=np.float64)
        return {"rows": int(m.shape[0]), "cols": int(m.shape[1] if m.ndim > 1 else 1), "data": m.ravel().tolist()}
    if node.isMap():
        names: Sequence[str] = node.keys()  # a FileNode, not a dict
        return {k: _storage_node(node.getNode(k)) for k in names}
    if node.isSeq():
        return [_storage_node(node.at(i)) for i in range(node.size())]
    if node.isString():
        return node.string()
    if node.isInt():
        return int(node.real())
    return float(node.real())


def read_calibration_yaml(path: Path) -> dict[str, Any]:
    """A YAML mapping: plain YAML (ROS, Kalibr, ours) or OpenCV's FileStorage YAML
    (``%YAML:1.0`` / ``!!opencv-matrix``, as ``cv2.FileStorage`` and OpenCV's calibration
    samples write), whose matrices become ``{rows, cols, data}`` like ROS's."""
    if not path.is_file() or not _is_opencv_storage(path):
        return read_yaml(path)
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
        try:
            root = fs.root()
            names: Sequence[str] = root.keys()
            return {k: _storage_node(root.getNode(k)) for k in names}
        finally:
            fs.release()
    except cv2.error as err:
        raise ConfigError(f"{path}: not a valid OpenCV FileStorage YAML: {err}") from err


def _matrix(data: Any, shape: tuple[int, int], where: str) -> F64:
    a = np.asarray(data, dtype=np.float64)
    if a.size != shape[0] * shape[1] or not np.all(np.isfinite(a)):
        raise ConfigError(f"{where}: expected {shape[0]}x{shape[1]} finite numbers, got {a.size} values")
    return a.reshape(shape)


def _rotation(r: F64, where: str) -> F64:
    if not np.allclose(r @ r.T, np.eye(3), atol=1e-4) or np.linalg.det(r) < 0:
        raise ConfigError(f"{where}: not a rotation matrix (R R^T != I or det < 0)")
    return r


def _coeffs(model: str, values: list[float], where: str) -> tuple[str, F64]:
    """(our model name, coefficients) of a distortion given in Kalibr's or ROS's terms."""
    v = [float(x) for x in values]
    if model in ("none",):
        return "plumb_bob", np.zeros(5)
    if model in ("radtan", "plumb_bob"):
        if len(v) == 4:
            v = [*v, 0.0]
        if len(v) != 5:
            raise ConfigError(f"{where}: {model} needs 4 or 5 coefficients (k1, k2, p1, p2[, k3]), got {len(v)}")
        return "plumb_bob", np.asarray(v)
    if len(v) != N_COEFFS["equidistant"]:
        raise ConfigError(f"{where}: equidistant needs 4 coefficients (k1, k2, k3, k4), got {len(v)}")
    return "equidistant", np.asarray(v)


def fov_deg(k: F64, model: str, coeffs: F64, width: int, height: int) -> tuple[float, float]:
    """Horizontal and vertical field of view through the principal point (pixel edges, distortion removed)."""
    cx, cy = k[0, 2], k[1, 2]
    pts = np.array([[-0.5, cy], [width - 0.5, cy], [cx, -0.5], [cx, height - 0.5]])
    xy = undistort_pixels(pts, k, model, coeffs)
    h = math.atan(-xy[0, 0]) + math.atan(xy[1, 0])
    v = math.atan(-xy[2, 1]) + math.atan(xy[3, 1])
    return math.degrees(h), math.degrees(v)


def _camera(k: F64, model: str, coeffs: F64, w: int, h: int, t: F64) -> CameraCalibration:
    hf, vf = fov_deg(k, model, coeffs, w, h)
    return CameraCalibration(k, coeffs, hf, vf, t, model)


def place_pair(r_rl: F64, t_rl: F64, mount_flu_m: tuple[float, float, float], pitch_deg: float) -> tuple[F64, F64]:
    """(T_body_left, T_body_right) of a pair with x_right = r_rl x_left + t_rl (see the module docstring)."""
    r_lr = r_rl.T  # right camera's axes in the left camera's frame
    c_r_in_l = -r_lr @ t_rl
    # the pair's own frame, in the left camera's coordinates: z the mean optical axis, x the
    # baseline (left -> right) made perpendicular to it, y = z x x (down)
    z = np.array([0.0, 0.0, 1.0]) + r_lr[:, 2]
    z /= np.linalg.norm(z)
    x = c_r_in_l - float(c_r_in_l @ z) * z
    if float(np.linalg.norm(x)) < 1e-9:
        raise ConfigError("the baseline lies along the optical axes: not a side-by-side stereo pair")
    x /= np.linalg.norm(x)
    m_in_l = np.stack([x, np.cross(z, x), z], axis=1)
    r_mid = _rot_y(math.radians(pitch_deg)) @ R_FLU_OPTICAL  # the pair's frame in the body
    r_bl = r_mid @ m_in_l.T
    r_br = r_bl @ r_lr
    p_l = np.asarray(mount_flu_m, dtype=np.float64) - 0.5 * (r_bl @ c_r_in_l)
    p_r = p_l + r_bl @ c_r_in_l
    out = []
    for r, pos in ((r_bl, p_l), (r_br, p_r)):
        t = np.eye(4)
        t[:3, :3] = r
        t[:3, 3] = pos
        out.append(t)
    return out[0], out[1]


def _pair(name: str, left: tuple[F64, str, F64, int, int], right: tuple[F64, str, F64, int, int],
          r_rl: F64, t_rl: F64, mount: tuple[float, float, float] | None, pitch: float | None,
          where: str) -> RigCalibration:
    if float(np.linalg.norm(t_rl)) < 1e-4:
        raise ConfigError(f"{where}: the two cameras are at the same place (|T| < 0.1 mm): no stereo baseline")
    if (left[3], left[4]) != (right[3], right[4]):
        raise ConfigError(f"{where}: the two cameras have different resolutions "
                          f"({left[3]}x{left[4]} and {right[3]}x{right[4]}); the rig needs one")
    if float((-r_rl.T @ t_rl)[0]) < 0.0:  # the second camera is left of the first: swap
        left, right = right, left
        r_rl, t_rl = r_rl.T, -r_rl.T @ t_rl
    t_bl, t_br = place_pair(r_rl, t_rl, mount or DEFAULT_MOUNT_FLU_M, pitch or 0.0)
    w, h = left[3], left[4]
    cams = {"left": _camera(left[0], left[1], left[2], w, h, t_bl),
            "right": _camera(right[0], right[1], right[2], w, h, t_br)}
    return RigCalibration(name, w, h, cams)


def _kalibr(data: dict[str, Any], path: Path, mount: tuple[float, float, float] | None,
            pitch: float | None) -> RigCalibration:
    chain = validate_model(KalibrChain, {"cam0": data.get("cam0"), "cam1": data.get("cam1")}, str(path))
    cams = []
    for key, c in (("cam0", chain.cam0), ("cam1", chain.cam1)):
        fu, fv, pu, pv = c.intrinsics
        k = np.array([[fu, 0.0, pu], [0.0, fv, pv], [0.0, 0.0, 1.0]])
        model, d = _coeffs(c.distortion_model, c.distortion_coeffs, f"{path}: {key}.distortion_coeffs")
        cams.append((k, model, d, c.resolution[0], c.resolution[1]))
    if chain.cam1.T_cn_cnm1 is None:
        raise ConfigError(f"{path}: cam1.T_cn_cnm1: missing (the transform from cam0 to cam1)")
    t = _matrix(chain.cam1.T_cn_cnm1, (4, 4), f"{path}: cam1.T_cn_cnm1")
    r = _rotation(t[:3, :3], f"{path}: cam1.T_cn_cnm1")
    return _pair(path.stem, cams[0], cams[1], r, t[:3, 3], mount, pitch, str(path))


def _ros_camera(path: Path, where: str) -> tuple[F64, str, F64, int, int]:
    if not path.is_file():
        raise ConfigError(f"{where}: {path}: no such file")
    cam = validate_model(RosCamera, read_calibration_yaml(path), str(path))
    k = _matrix(cam.camera_matrix.data, (3, 3), f"{path}: camera_matrix")
    model, d = _coeffs(cam.distortion_model, cam.distortion_coefficients.data, f"{path}: distortion_coefficients")
    return k, model, d, cam.image_width, cam.image_height


def _ros_pair(data: dict[str, Any], path: Path, mount: tuple[float, float, float] | None,
              pitch: float | None) -> RigCalibration:
    pair = validate_model(RosPair, data, str(path))
    base = path.parent
    left = _ros_camera(base / pair.left, f"{path}: left")
    right = _ros_camera(base / pair.right, f"{path}: right")
    ext, where = pair.extrinsics, f"{path}: extrinsics"
    if isinstance(ext, str):
        f = base / ext
        if not f.is_file():
            raise ConfigError(f"{where}: {f}: no such file")
        d = read_calibration_yaml(f)
        d = {k: (v["data"] if isinstance(v, dict) and "data" in v else v) for k, v in d.items() if k in ("R", "T")}
        ext, where = validate_model(Extrinsics, d, str(f)), str(f)
    r = _rotation(_matrix(ext.R, (3, 3), f"{where}: R" if isinstance(pair.extrinsics, str) else f"{where}.R"),
                  f"{where}: R")
    t = np.asarray(ext.T, dtype=np.float64)
    return _pair(pair.name, left, right, r, t, mount, pitch, str(path))


def _stack(path: Path) -> RigCalibration:
    rig = RigCalibration.from_yaml(path)
    for n, c in rig.cameras.items():
        r = c.T_body_camera[:3, :3]
        if not np.allclose(r @ r.T, np.eye(3), atol=1e-5):
            raise ConfigError(f"{path}: cameras.{n}.T_body_camera: rotation is not orthonormal")
    return rig


def scale_rig(rig: RigCalibration, width: int, height: int) -> RigCalibration:
    """The same rig at another resolution (intrinsics scaled; distortion is resolution-free)."""
    if (width, height) == (rig.image_width, rig.image_height):
        return rig
    sx, sy = width / rig.image_width, height / rig.image_height
    cams = {}
    for n, c in rig.cameras.items():
        k = c.camera_matrix.copy()
        k[0, 0] *= sx
        k[1, 1] *= sy
        k[0, 2] = (k[0, 2] + 0.5) * sx - 0.5  # pixel centres stay pixel centres
        k[1, 2] = (k[1, 2] + 0.5) * sy - 0.5
        cams[n] = _camera(k, c.distortion_model, c.distortion, width, height, c.T_body_camera)
    return RigCalibration(rig.rig_name, width, height, cams, rig.depth_kind)


def load_rig_file(path: str | Path, width: int | None = None, height: int | None = None,
                  mount_position_flu_m: tuple[float, float, float] | None = None,
                  pitch_deg: float | None = None) -> RigCalibration:
    """The rig calibration of a rig file of any supported kind (see the module docstring)."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"rig file {p}: no such file")
    data = read_yaml(p)
    placed = mount_position_flu_m is not None or pitch_deg is not None
    if "cameras" in data:
        if placed:
            raise ConfigError(f"{p}: holds T_body_camera for each camera; mount_position_flu_m and pitch_deg "
                              f"apply only to Kalibr and ROS files")
        rig = _stack(p)
    elif "cam0" in data or "cam1" in data:
        rig = _kalibr(data, p, mount_position_flu_m, pitch_deg)
    elif "left" in data or "right" in data:
        rig = _ros_pair(data, p, mount_position_flu_m, pitch_deg)
    elif "hfov_deg" in data:
        pr = validate_model(RigPreset, data, str(p))
        if placed:
            pr = pr.model_copy(update={k: v for k, v in (("mount_position_flu_m", mount_position_flu_m),
                                                         ("pitch_deg", pitch_deg)) if v is not None})
        return build_calibration(pr, width or DEFAULT_SIZE[0], height or DEFAULT_SIZE[1])
    else:
        raise ConfigError(
            f"{p}: not a rig file: expected a rig geometry (hfov_deg, total_hfov_deg, baseline_m), the stack's "
            f"calibration (cameras: left, right), a Kalibr camchain (cam0, cam1) or a ROS pair "
            f"(left, right, extrinsics); top-level keys are {sorted(data)}"
        )
    return scale_rig(rig, width or rig.image_width, height or rig.image_height)
