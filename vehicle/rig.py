"""The wide stereo rig: two pinhole cameras yawed outward, rendered with PyBullet's TinyRenderer.

Geometry (all documented in the calibration file the stack reads):

* Camera optical frame is OpenCV's (x right, y down, z forward). A preset rig has square
  pixels and no distortion; a rig from a file (``RigConfig.file``: the stack's calibration,
  Kalibr camchain or ROS camera_calibration pair, see vehicle.calibration_io) may have any
  intrinsics and plumb_bob or equidistant distortion (rendered as vehicle.lens describes).
* Pixel coordinates follow OpenCV: the centre of the top-left pixel is (0, 0), so the image
  centre is ``cx = (W - 1) / 2``, ``cy = (H - 1) / 2``; ``fx = fy = (W / 2) / tan(HFOV / 2)``.
* The left camera sits at ``+baseline/2`` on body y and is yawed ``+yaw`` (toward +y, left);
  the right camera at ``-baseline/2``, yawed ``-yaw``; ``yaw = (total_hfov - hfov) / 2``.
  An optional ``pitch_deg`` tilts both down.
* Depth images are **z-depth** (along the optical axis) in metres, float32, converted from the
  OpenGL depth buffer with ``z = far * near / (far - (far - near) * d)``. Pixels that see
  nothing (sky) read ``far_m``.

Two camera models (``StereoRig(camera_model=...)``), the same poses and fields of view:

* ``calibrated`` (flights): view and projection matrices computed from the calibration in
  double precision, so a rendered pixel is exactly where ``K`` and ``T_body_camera`` put it;
  distortion supported.
* ``pybullet``: PyBullet's own camera helpers, ``computeViewMatrix`` (eye, a point one metre
  along the optical axis, the camera's up) and ``computeProjectionMatrixFOV`` (the
  calibration's vertical FOV), which work in float32: the matrices differ from the calibrated
  ones in the last bits, which moves a few edge pixels. Ideal pinholes only. depthtrain's
  procedural data sets were rendered this way; the model keeps them reproducible.

A render has TinyRenderer's default light and no shadows unless given a :class:`Lighting`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Protocol

import numpy as np
import pybullet as p
import yaml
from numpy.typing import ArrayLike, NDArray
from pydantic import Field, model_validator

from vehicle.config import StrictModel, load_yaml_model, read_yaml, resolve_preset, validate_model
from vehicle.errors import ConfigError, SimulationError
from vehicle.frames import quat_xyzw_to_matrix
from vehicle.lens import N_COEFFS, LensRender, distort_normalized, has_distortion, lens_render

F64 = NDArray[np.float64]
CameraName = Literal["left", "right"]
CameraModel = Literal["calibrated", "pybullet"]
CAMERA_IDS: dict[str, int] = {"left": 0, "right": 1}

RESOLUTIONS: dict[str, tuple[int, int]] = {"160x120": (160, 120), "320x240": (320, 240), "640x480": (640, 480)}

# Columns: optical x, y, z expressed in FLU (x right = -y_flu, y down = -z_flu, z fwd = x_flu).
R_FLU_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
# OpenGL camera (x right, y up, looking along -z) from the optical frame.
_R_GL_OPTICAL = np.diag([1.0, -1.0, -1.0])


class RigPreset(StrictModel):
    """A rig geometry (``fixtures/vehicle/rigs/<name>.yaml``)."""

    name: str
    hfov_deg: float = Field(gt=1, lt=179)
    total_hfov_deg: float = Field(gt=1, lt=359)
    baseline_m: float = Field(gt=0)
    mount_position_flu_m: tuple[float, float, float] = (0.12, 0.0, 0.02)
    pitch_deg: float = 0.0
    near_m: float = Field(default=0.05, gt=0)
    far_m: float = Field(default=60.0, gt=0)

    @model_validator(mode="after")
    def _check(self) -> RigPreset:
        if self.total_hfov_deg < self.hfov_deg:
            raise ValueError("total_hfov_deg must be >= hfov_deg")
        if self.total_hfov_deg > 2 * self.hfov_deg:
            raise ValueError("total_hfov_deg > 2 * hfov_deg: the cameras would not overlap")
        if self.far_m <= self.near_m:
            raise ValueError("far_m must be > near_m")
        return self

    @property
    def yaw_deg(self) -> float:
        """Outward yaw of each camera."""
        return (self.total_hfov_deg - self.hfov_deg) / 2.0


def load_rig_preset(name_or_path: str | Path) -> RigPreset:
    return load_yaml_model(RigPreset, resolve_preset(name_or_path, "rigs"))


class RigConfig(StrictModel):
    """Which rig the simulation carries: a preset and a resolution, or a calibration file.

    With ``file`` (the stack's calibration YAML, a Kalibr camchain or a ROS camera_calibration
    pair: vehicle.calibration_io) the rig is the file's: intrinsics, distortion, relative pose
    and resolution; ``width``/``height`` rescale it. ``mount_position_flu_m`` and ``pitch_deg``
    place an imported pair that has no body pose (Kalibr, ROS) on the body.
    """

    preset: str = "sim"
    resolution: Literal["160x120", "320x240", "640x480"] = "320x240"
    baseline_m: float | None = Field(default=None, gt=0)
    file: str | None = None
    width: int | None = Field(default=None, ge=16, le=4096)
    height: int | None = Field(default=None, ge=16, le=4096)
    mount_position_flu_m: tuple[float, float, float] | None = None
    pitch_deg: float | None = None
    near_m: float = Field(default=0.05, gt=0)  # clip planes of a file rig (a preset has its own)
    far_m: float = Field(default=60.0, gt=0)

    def resolve(self) -> tuple[RigPreset, int, int]:
        """The preset and resolution of a preset rig (a file rig: an approximate preset, see build)."""
        if self.file is not None:
            rig = self.build_calibration()
            return _preset_of(rig, self.near_m, self.far_m), rig.image_width, rig.image_height
        pr = load_rig_preset(self.preset)
        if self.baseline_m is not None:
            pr = validate_model(RigPreset, {**pr.model_dump(), "baseline_m": self.baseline_m}, "rig")
        w, h = RESOLUTIONS[self.resolution]
        if self.width is not None or self.height is not None:
            w, h = self.width or w, self.height or h
        return pr, w, h

    def build_calibration(self) -> RigCalibration:
        """The calibration the rig renders (and the stack reads)."""
        if self.file is None:
            pr, w, h = self.resolve()
            return build_calibration(pr, w, h)
        from vehicle.calibration_io import load_rig_file

        return load_rig_file(self.file, width=self.width, height=self.height,
                             mount_position_flu_m=self.mount_position_flu_m, pitch_deg=self.pitch_deg)

    def build(self, renderer: int = p.ER_TINY_RENDERER) -> StereoRig:
        """The rig itself."""
        if self.file is None:
            pr, w, h = self.resolve()
            return StereoRig(pr, w, h, renderer)
        rig = self.build_calibration()
        return StereoRig(_preset_of(rig, self.near_m, self.far_m), rig.image_width, rig.image_height, renderer,
                         calibration=rig)


def _preset_of(rig: RigCalibration, near_m: float, far_m: float) -> RigPreset:
    """A preset-shaped summary of a file rig (name, FOVs, baseline, clip planes; not validated:
    a pair from a file need not be symmetric)."""
    cl, cr = rig.cameras["left"], rig.cameras["right"]
    yaw = math.degrees(math.atan2(cl.T_body_camera[1, 2], cl.T_body_camera[0, 2])
                       - math.atan2(cr.T_body_camera[1, 2], cr.T_body_camera[0, 2])) / 2.0
    base = float(np.linalg.norm(cl.T_body_camera[:3, 3] - cr.T_body_camera[:3, 3]))
    mid = (cl.T_body_camera[:3, 3] + cr.T_body_camera[:3, 3]) / 2.0
    return RigPreset.model_construct(
        name=rig.rig_name, hfov_deg=cl.hfov_deg, total_hfov_deg=cl.hfov_deg + 2.0 * yaw, baseline_m=base,
        mount_position_flu_m=(float(mid[0]), float(mid[1]), float(mid[2])), pitch_deg=0.0, near_m=near_m, far_m=far_m,
    )


def _rot_z(a: float) -> F64:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rot_y(a: float) -> F64:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rotation_yaw_pitch(yaw_rad: float, pitch_rad: float) -> F64:
    """R_enu_flu of a body yawed ``yaw_rad`` (about ENU z, 0 = east) then pitched ``pitch_rad``
    (about body y; positive = nose down), no roll."""
    return _rot_z(yaw_rad) @ _rot_y(pitch_rad)


@dataclass(frozen=True)
class CameraCalibration:
    camera_matrix: F64  # 3×3 K
    distortion: F64  # plumb_bob: k1, k2, p1, p2, k3 (all zero on a preset rig); equidistant: k1..k4
    hfov_deg: float
    vfov_deg: float
    T_body_camera: F64  # 4×4, optical frame -> body FLU
    distortion_model: str = "plumb_bob"  # or "equidistant" (vehicle.lens)

    def to_dict(self) -> dict[str, Any]:
        n = len(self.distortion)
        return {
            "camera_matrix": {"rows": 3, "cols": 3, "data": [float(v) for v in self.camera_matrix.ravel()]},
            "distortion_model": self.distortion_model,
            "distortion_coefficients": {"rows": 1, "cols": n, "data": [float(v) for v in self.distortion]},
            "hfov_deg": float(self.hfov_deg),
            "vfov_deg": float(self.vfov_deg),
            "T_body_camera": {"rows": 4, "cols": 4, "data": [float(v) for v in self.T_body_camera.ravel()]},
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str) -> CameraCalibration:
        try:
            model = str(d.get("distortion_model", "plumb_bob"))
            if model not in N_COEFFS:
                raise ValueError(f"distortion_model {model!r}: expected one of {sorted(N_COEFFS)}")
            k = np.array(d["camera_matrix"]["data"], dtype=float).reshape(3, 3)
            dist = np.array(d["distortion_coefficients"]["data"], dtype=float).reshape(N_COEFFS[model])
            t = np.array(d["T_body_camera"]["data"], dtype=float).reshape(4, 4)
            return cls(k, dist, float(d["hfov_deg"]), float(d["vfov_deg"]), t, model)
        except (KeyError, TypeError, ValueError) as err:
            raise ConfigError(f"{where}: malformed camera calibration: {err!r}") from err


@dataclass(frozen=True)
class RigCalibration:
    """Intrinsics and extrinsics of both cameras, exactly as simulated (the file the stack reads)."""

    rig_name: str
    image_width: int
    image_height: int
    cameras: dict[str, CameraCalibration]
    depth_kind: str = "z"

    def to_dict(self) -> dict[str, Any]:
        return {
            "rig_name": self.rig_name,
            "depth_kind": self.depth_kind,
            "image_width": self.image_width,
            "image_height": self.image_height,
            "cameras": {n: self.cameras[n].to_dict() for n in ("left", "right")},
        }

    def to_yaml(self, path: str | Path) -> Path:
        out = Path(path)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(yaml.safe_dump(self.to_dict(), sort_keys=False, default_flow_style=None))
        return out

    @classmethod
    def from_yaml(cls, path: str | Path) -> RigCalibration:
        pth = Path(path)
        d = read_yaml(pth)
        try:
            cams = {n: CameraCalibration.from_dict(d["cameras"][n], f"{pth}: cameras.{n}") for n in ("left", "right")}
            return cls(str(d["rig_name"]), int(d["image_width"]), int(d["image_height"]), cams, str(d["depth_kind"]))
        except (KeyError, TypeError) as err:
            raise ConfigError(f"{pth}: not a rig calibration file: {err!r}") from err


@dataclass(frozen=True)
class CameraImage:
    camera_id: int  # 0 left, 1 right
    time_ns: int  # capture time (sim)
    rgb: NDArray[np.uint8]  # H×W×3
    depth: NDArray[np.float32]  # H×W, z-depth metres


@dataclass(frozen=True)
class StereoFrame:
    time_ns: int
    left: CameraImage
    right: CameraImage

    def camera(self, camera_id: int) -> CameraImage:
        return self.left if camera_id == 0 else self.right


class PoseSource(Protocol):
    """What the rig needs from a simulation (implemented by :class:`~vehicle.sim.Simulation`)."""

    @property
    def client_id(self) -> int: ...

    @property
    def time_ns(self) -> int: ...

    def body_pose(self) -> tuple[F64, F64]:
        """(position ENU, R_enu_flu) of the body now."""
        ...


@dataclass(frozen=True)
class StaticPose:
    """A :class:`PoseSource` without a simulation: a body pose in a client built by other means."""

    client_id: int
    position_enu_m: F64
    R_enu_flu: F64
    time_ns: int = 0

    def body_pose(self) -> tuple[F64, F64]:
        return self.position_enu_m, self.R_enu_flu


@dataclass(frozen=True)
class Lighting:
    """TinyRenderer's directional light of a render, and whether it casts shadows."""

    direction_enu: tuple[float, float, float]  # toward the light
    color_rgb: tuple[float, float, float]
    ambient: float
    diffuse: float
    shadow: bool = True

    def camera_image_args(self) -> dict[str, Any]:
        """The keyword arguments of ``p.getCameraImage`` that set this light."""
        return {"lightDirection": list(self.direction_enu), "lightColor": list(self.color_rgb),
                "lightAmbientCoeff": self.ambient, "lightDiffuseCoeff": self.diffuse,
                "shadow": int(self.shadow)}


def build_calibration(preset: RigPreset, width: int, height: int) -> RigCalibration:
    hfov = math.radians(preset.hfov_deg)
    f = (width / 2.0) / math.tan(hfov / 2.0)
    vfov = 2.0 * math.atan((height / 2.0) / f)
    k = np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])
    yaw = math.radians(preset.yaw_deg)
    pitch = math.radians(preset.pitch_deg)
    mount = np.asarray(preset.mount_position_flu_m, dtype=float)
    cams = {}
    for name, sign in (("left", 1.0), ("right", -1.0)):
        r = _rot_z(sign * yaw) @ _rot_y(pitch) @ R_FLU_OPTICAL
        t = np.eye(4)
        t[:3, :3] = r
        t[:3, 3] = mount + np.array([0.0, sign * preset.baseline_m / 2.0, 0.0])
        cams[name] = CameraCalibration(k.copy(), np.zeros(5), preset.hfov_deg, math.degrees(vfov), t)
    return RigCalibration(preset.name, width, height, cams)


def opengl_projection(k: F64, width: int, height: int, near: float, far: float) -> list[float]:
    """Column-major OpenGL projection that maps optical points to the OpenCV pixel of ``k``.

    x_ndc = 2 (u + 0.5) / W - 1 and y_ndc = 1 - 2 (v + 0.5) / H for the OpenCV pixel (u, v).
    """
    fx, fy, cx, cy = k[0, 0], k[1, 1], k[0, 2], k[1, 2]
    m = np.zeros((4, 4))
    m[0, 0] = 2 * fx / width
    m[0, 2] = -(2 * (cx + 0.5) / width - 1)
    m[1, 1] = 2 * fy / height
    m[1, 2] = (2 * (cy + 0.5) / height - 1)
    m[2, 2] = -(far + near) / (far - near)
    m[2, 3] = -2 * far * near / (far - near)
    m[3, 2] = -1.0
    return [float(v) for v in m.T.ravel()]


def depth_buffer_to_z(buf: NDArray[np.floating[Any]], near: float, far: float) -> NDArray[np.float32]:
    """OpenGL depth-buffer values in [0, 1] -> z-depth in metres (``far`` where nothing was hit)."""
    d = np.asarray(buf, dtype=np.float64)
    z = far * near / (far - (far - near) * d)
    return np.minimum(z, far).astype(np.float32)


class StereoRig:
    """Renders both cameras at the body's current pose. Created by :class:`~vehicle.sim.Simulation`."""

    def __init__(self, preset: RigPreset, width: int, height: int, renderer: int = p.ER_TINY_RENDERER,
                 calibration: RigCalibration | None = None, camera_model: CameraModel = "calibrated") -> None:
        self.preset = preset
        self.width = width
        self.height = height
        self.renderer = renderer
        self.camera_model = camera_model
        self.calibration = build_calibration(preset, width, height) if calibration is None else calibration
        #: distorted cameras: the wide pinhole render and its remap (vehicle.lens)
        self.lens: dict[str, LensRender] = {
            n: lens_render(c.camera_matrix, c.distortion_model, c.distortion, width, height, f"rig camera {n}")
            for n, c in self.calibration.cameras.items() if has_distortion(c.distortion, c.distortion_model)
        }
        if camera_model == "pybullet" and self.lens:
            raise ConfigError(f"rig {preset.name!r}: the pybullet camera model renders ideal pinholes only")
        self._proj: dict[str, Any] = {}
        for n, c in self.calibration.cameras.items():
            lens = self.lens.get(n)
            k, (w, h) = (c.camera_matrix, (width, height)) if lens is None else (lens.render_k, lens.render_size)
            if camera_model == "pybullet":
                self._proj[n] = p.computeProjectionMatrixFOV(c.vfov_deg, width / height, preset.near_m, preset.far_m)
            else:
                self._proj[n] = opengl_projection(k, w, h, preset.near_m, preset.far_m)

    def camera_pose_enu(self, src: PoseSource, camera: CameraName) -> tuple[F64, F64]:
        """(position ENU, R_enu_optical) of one camera now."""
        pos, r_wb = src.body_pose()
        t_bc = self.calibration.cameras[camera].T_body_camera
        return pos + r_wb @ t_bc[:3, 3], r_wb @ t_bc[:3, :3]

    def look_at_enu(self, src: PoseSource, camera: CameraName) -> tuple[F64, F64, F64]:
        """(eye, a point one metre along the optical axis, the camera's up) of one camera now, ENU."""
        pos, r_wb = src.body_pose()
        t_bc = self.calibration.cameras[camera].T_body_camera
        eye = pos + r_wb @ np.ascontiguousarray(t_bc[:3, 3])
        axis = r_wb @ np.ascontiguousarray(t_bc[:3, 2])
        up = r_wb @ np.ascontiguousarray(-t_bc[:3, 1])
        return eye, eye + axis, up

    def view_matrix(self, src: PoseSource, camera: CameraName) -> list[float]:
        if self.camera_model == "pybullet":
            eye, target, up = self.look_at_enu(src, camera)
            return list(p.computeViewMatrix(eye.tolist(), target.tolist(), up.tolist()))
        c_pos, r_wc = self.camera_pose_enu(src, camera)
        r_gl_w = _R_GL_OPTICAL @ r_wc.T
        m = np.eye(4)
        m[:3, :3] = r_gl_w
        m[:3, 3] = -r_gl_w @ c_pos
        return [float(v) for v in m.T.ravel()]

    def render_camera(self, src: PoseSource, camera: CameraName, lighting: Lighting | None = None) -> CameraImage:
        lens = self.lens.get(camera)
        w, h = (self.width, self.height) if lens is None else lens.render_size
        light = {"shadow": 0} if lighting is None else lighting.camera_image_args()
        try:
            _, _, rgba, depth, _ = p.getCameraImage(
                w,
                h,
                viewMatrix=self.view_matrix(src, camera),
                projectionMatrix=self._proj[camera],
                renderer=self.renderer,
                flags=p.ER_NO_SEGMENTATION_MASK,
                physicsClientId=src.client_id,
                **light,
            )
        except p.error as err:
            raise SimulationError(f"render of camera {camera!r} failed: {err}") from err
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4)[:, :, :3].copy()
        z = depth_buffer_to_z(np.asarray(depth, dtype=np.float32).reshape(h, w), self.preset.near_m, self.preset.far_m)
        if lens is not None:
            rgb, z = lens.apply_rgb(rgb), lens.apply_depth(z)
        return CameraImage(CAMERA_IDS[camera], src.time_ns, rgb, z)

    def render(self, src: PoseSource, lighting: Lighting | None = None) -> StereoFrame:
        """Both cameras at the current sim time."""
        return StereoFrame(src.time_ns, self.render_camera(src, "left", lighting),
                           self.render_camera(src, "right", lighting))

    def project(self, src: PoseSource, camera: CameraName, points_enu_m: ArrayLike) -> tuple[F64, F64]:
        """OpenCV pixel coordinates (N×2) and z-depth (N,) of world points in one camera."""
        pts = np.atleast_2d(np.asarray(points_enu_m, dtype=float))
        c_pos, r_wc = self.camera_pose_enu(src, camera)
        pc = (pts - c_pos) @ r_wc  # rows: R_wc^T (p - c)
        cal = self.calibration.cameras[camera]
        k = cal.camera_matrix
        z = pc[:, 2]
        if camera in self.lens:
            return distort_normalized(pc[:, :2] / z[:, None], k, cal.distortion_model, cal.distortion), z
        uv = np.stack([k[0, 0] * pc[:, 0] / z + k[0, 2], k[1, 1] * pc[:, 1] / z + k[1, 2]], axis=1)
        return uv, z


def pose_from_state(position_enu_m: ArrayLike, quat_xyzw: ArrayLike) -> tuple[F64, F64]:
    return np.asarray(position_enu_m, dtype=float), quat_xyzw_to_matrix(quat_xyzw)
