"""Topic names, frame ids and the ROS 2 message types of a flight bag, and their conversions.

Choices (documented here, pinned by tests/unit/hil/record):

- Bag: rosbag2 version 9, MCAP storage with zstd chunk compression, message types from
  rosbags' ROS 2 Jazzy typestore, so ``ros2 bag info``/``play`` and Foxglove read it with no
  custom package.
- Frames follow REP-103/105: ``map`` is the simulation's ENU world frame, ``base_link`` the body
  in FLU. MAVLink/NED quantities are converted with :mod:`vehicle.frames` before writing.
- ``/odom/truth`` (nav_msgs/Odometry): frame ``map``, child ``base_link``; pose = true position
  ENU and attitude body FLU -> ENU; twist = true velocity expressed in ``base_link`` (FLU), as
  REP-105 asks of Odometry twists; angular velocity is not recorded (zeros).
- ``/odom/estimate`` (nav_msgs/Odometry): the autopilot's estimate, frame ``odom`` (its local
  NED frame as ENU: origin where the autopilot initialised, as PX4's EKF origin), child
  ``base_link_est``; pose = estimated position (NED -> ENU), orientation = the estimated yaw
  only (roll = pitch = 0, yaw NED -> ENU); twist = estimated velocity rotated into that
  yaw-only body frame.
- ``/tf_static`` (tf2_msgs/TFMessage): ``map`` -> ``odom``, the estimate's origin in the world,
  when the harness gives it (:meth:`FlightRecorder.set_estimate_origin`), so Foxglove draws
  truth and estimate in one frame.
- ``/truth/min_clearance`` (std_msgs/Float64): metres to the nearest obstacle.
- Images: ``/camera/{left,right}/image_raw`` (sensor_msgs/Image ``rgb8``) and
  ``/camera/{left,right}/depth`` (``32FC1`` z-depth metres), frame ids
  ``camera_{left,right}_optical`` (OpenCV optical frame); header stamp = capture time.
- ``/camera/frame_set`` (std_msgs/String, JSON ``{"seq", "capture_ns", "images"}``): one per
  capture, naming what was sent (a dropped camera is absent); ROS 2 headers have no sequence
  number, so this carries it.
- ``/stack/setpoint`` (geometry_msgs/TwistStamped): the stack's setpoint for viewers: frame
  ``map``, velocity ENU, angular.z = yaw rate about ENU up; header stamp = the capture time of the
  frame it answers, bag time = when the harness applied it.
- ``/stack/setpoint_mavlink`` (std_msgs/String, JSON): the exact MAVLink fields (NED velocity,
  yaw, yaw rate, type_mask, frame, capture and applied times); ``load_record`` reads this one.
- ``/stack/values/<name>`` (std_msgs/Float64): each NAMED_VALUE_FLOAT of the stack on its own
  topic, so Foxglove/PlotJuggler plot it directly; Float64 has no header, so the *bag time* is
  the value's time (the frame's capture time).
- ``/stack/view/{left,right}/depth`` (sensor_msgs/Image ``32FC1``, metres) and
  ``/stack/view/{left,right}/weights`` (``32FC1``, dimensionless): the stack's view of a frame
  (its refined depth and each pixel's superpixel weight D·W_h, downsampled; see
  ``avoidance/view.py``), header stamp = the frame's capture time, frame ids
  ``camera_{left,right}_optical``. Written when the flight records images.
- ``/events``, ``/collisions``, ``/flight/summary`` (std_msgs/String, JSON).

Every message's bag (log) time is its own sim time in ns (not the time it was recorded): a
stack value is therefore stamped earlier than the state written just before it; MCAP readers
order by the chunk indexes, and the salvage path for killed flights sorts.
"""

from __future__ import annotations

import json
import math
import re
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from hil.record.errors import RecordError
from vehicle.frames import (
    ned_to_enu,
    quat_xyzw_to_matrix,
    wrap_pi,
    yaw_enu_to_ned,
    yaw_ned_to_enu,
)

FloatArray = NDArray[np.float64]

TYPESTORE: Typestore = get_typestore(Stores.ROS2_JAZZY)

T_ODOM = "nav_msgs/msg/Odometry"
T_IMAGE = "sensor_msgs/msg/Image"
T_TWIST = "geometry_msgs/msg/TwistStamped"
T_STRING = "std_msgs/msg/String"
T_FLOAT = "std_msgs/msg/Float64"
T_TF = "tf2_msgs/msg/TFMessage"

TOPIC_ODOM_TRUTH = "/odom/truth"
TOPIC_ODOM_EST = "/odom/estimate"
TOPIC_CLEARANCE = "/truth/min_clearance"
TOPIC_FRAME_SET = "/camera/frame_set"
TOPIC_SETPOINT = "/stack/setpoint"
TOPIC_SETPOINT_MAV = "/stack/setpoint_mavlink"
TOPIC_VALUES_PREFIX = "/stack/values/"
TOPIC_EVENTS = "/events"
TOPIC_COLLISIONS = "/collisions"
TOPIC_SUMMARY = "/flight/summary"
TOPIC_TF_STATIC = "/tf_static"
TOPIC_VIEW_PREFIX = "/stack/view/"
#: the stack's view images: kind on the wire (0 depth, 1 weights) -> topic leaf
VIEW_KINDS = {0: "depth", 1: "weights"}

FRAME_MAP = "map"
FRAME_ODOM = "odom"
FRAME_BODY = "base_link"
FRAME_BODY_EST = "base_link_est"

# Image slots: (camera name, kind) -> topic. Camera ids follow the frame transport: 0 left, 1 right.
CAMERA_NAMES = {0: "left", 1: "right"}
CAMERA_IDS = {v: k for k, v in CAMERA_NAMES.items()}
IMAGE_TOPICS = {
    ("left", "rgb"): "/camera/left/image_raw",
    ("right", "rgb"): "/camera/right/image_raw",
    ("left", "depth"): "/camera/left/depth",
    ("right", "depth"): "/camera/right/depth",
}
TOPIC_TO_SLOT = {v: k for k, v in IMAGE_TOPICS.items()}
VIEW_TOPICS = {(cam, kind): f"{TOPIC_VIEW_PREFIX}{cam}/{kind}" for cam in ("left", "right")
               for kind in ("depth", "weights")}

_NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")

_Header = TYPESTORE.types["std_msgs/msg/Header"]
_Time = TYPESTORE.types["builtin_interfaces/msg/Time"]
_Odometry = TYPESTORE.types[T_ODOM]
_PoseWithCov = TYPESTORE.types["geometry_msgs/msg/PoseWithCovariance"]
_TwistWithCov = TYPESTORE.types["geometry_msgs/msg/TwistWithCovariance"]
_Pose = TYPESTORE.types["geometry_msgs/msg/Pose"]
_Twist = TYPESTORE.types["geometry_msgs/msg/Twist"]
_Point = TYPESTORE.types["geometry_msgs/msg/Point"]
_Quat = TYPESTORE.types["geometry_msgs/msg/Quaternion"]
_Vector3 = TYPESTORE.types["geometry_msgs/msg/Vector3"]
_TwistStamped = TYPESTORE.types[T_TWIST]
_Image = TYPESTORE.types[T_IMAGE]
_String = TYPESTORE.types[T_STRING]
_Float64 = TYPESTORE.types[T_FLOAT]
_TFMessage = TYPESTORE.types[T_TF]
_TransformStamped = TYPESTORE.types["geometry_msgs/msg/TransformStamped"]
_Transform = TYPESTORE.types["geometry_msgs/msg/Transform"]


def value_topic(name: str) -> str:
    """Topic of a stack value; the name must be a valid ROS 2 topic token."""
    if not _NAME_RE.match(name):
        raise RecordError(
            f"stack value name {name!r} is not a valid topic token "
            "(a letter, then letters, digits or '_')"
        )
    return TOPIC_VALUES_PREFIX + name


def check_time_ns(t_ns: Any, what: str, unit: str = "sim nanoseconds") -> int:
    """An integer sim time in ns (or a count, with ``unit``), >= 0 (numpy integers accepted)."""
    if isinstance(t_ns, bool) or not isinstance(t_ns, int | np.integer):
        raise RecordError(f"{what} must be an integer number of {unit}, got {t_ns!r}")
    t = int(t_ns)
    if t < 0:
        raise RecordError(f"{what} must be >= 0, got {t}")
    return t


def vec(v: Any, n: int, what: str) -> FloatArray:
    a = np.asarray(v, dtype=np.float64)
    if a.shape != (n,):
        raise RecordError(f"{what} must have shape ({n},), got {a.shape}")
    return a


def stamp(t_ns: int) -> Any:
    return _Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)


def stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _header(t_ns: int, frame_id: str) -> Any:
    return _Header(stamp=stamp(t_ns), frame_id=frame_id)


def _rot_z(yaw: float) -> FloatArray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _odometry(
    t_ns: int, frame: str, child: str, p_enu: FloatArray, q_xyzw: FloatArray, v_body: FloatArray
) -> Any:
    zeros36 = np.zeros(36, dtype=np.float64)
    return _Odometry(
        header=_header(t_ns, frame),
        child_frame_id=child,
        pose=_PoseWithCov(
            pose=_Pose(
                position=_Point(x=float(p_enu[0]), y=float(p_enu[1]), z=float(p_enu[2])),
                orientation=_Quat(
                    x=float(q_xyzw[0]), y=float(q_xyzw[1]), z=float(q_xyzw[2]), w=float(q_xyzw[3])
                ),
            ),
            covariance=zeros36,
        ),
        twist=_TwistWithCov(
            twist=_Twist(
                linear=_Vector3(x=float(v_body[0]), y=float(v_body[1]), z=float(v_body[2])),
                angular=_Vector3(x=0.0, y=0.0, z=0.0),
            ),
            covariance=zeros36.copy(),
        ),
    )


def truth_odometry(t_ns: int, p_enu: FloatArray, v_enu: FloatArray, q_xyzw: FloatArray) -> Any:
    r = quat_xyzw_to_matrix(q_xyzw)
    return _odometry(t_ns, FRAME_MAP, FRAME_BODY, p_enu, q_xyzw, r.T @ v_enu)


def estimate_odometry(t_ns: int, p_ned: FloatArray, v_ned: FloatArray, yaw_ned: float) -> Any:
    yaw_enu = yaw_ned_to_enu(yaw_ned)
    q = np.array([0.0, 0.0, math.sin(yaw_enu / 2), math.cos(yaw_enu / 2)])
    v_body = _rot_z(yaw_enu).T @ ned_to_enu(v_ned)
    return _odometry(t_ns, FRAME_ODOM, FRAME_BODY_EST, ned_to_enu(p_ned), q, v_body)


def _pose_arrays(msg: Any) -> tuple[FloatArray, FloatArray, FloatArray]:
    p = msg.pose.pose.position
    o = msg.pose.pose.orientation
    v = msg.twist.twist.linear
    return (
        np.array([p.x, p.y, p.z]),
        np.array([o.x, o.y, o.z, o.w]),
        np.array([v.x, v.y, v.z]),
    )


def parse_truth(msg: Any) -> tuple[int, FloatArray, FloatArray, FloatArray]:
    """(t_ns, position ENU, velocity ENU, quat xyzw) of a /odom/truth message."""
    p, q, v_body = _pose_arrays(msg)
    return stamp_ns(msg.header), p, quat_xyzw_to_matrix(q) @ v_body, q


def parse_estimate(msg: Any) -> tuple[int, FloatArray, FloatArray, float]:
    """(t_ns, position NED, velocity NED, yaw NED rad) of an /odom/estimate message."""
    p, q, v_body = _pose_arrays(msg)
    yaw_enu = math.atan2(2 * (q[3] * q[2] + q[0] * q[1]), 1 - 2 * (q[1] ** 2 + q[2] ** 2))
    v_enu = _rot_z(yaw_enu) @ v_body
    # ned_to_enu is its own inverse.
    return stamp_ns(msg.header), ned_to_enu(p), ned_to_enu(v_enu), yaw_enu_to_ned(yaw_enu)


def origin_tf(t_ns: int, origin_enu: FloatArray) -> Any:
    """``map`` -> ``odom``: where the estimate's local frame sits in the world (no rotation)."""
    return _TFMessage(transforms=[_TransformStamped(
        header=_header(t_ns, FRAME_MAP),
        child_frame_id=FRAME_ODOM,
        transform=_Transform(
            translation=_Vector3(x=float(origin_enu[0]), y=float(origin_enu[1]), z=float(origin_enu[2])),
            rotation=_Quat(x=0.0, y=0.0, z=0.0, w=1.0),
        ),
    )])


def parse_origin_tf(msg: Any) -> FloatArray | None:
    for tf in msg.transforms:
        if tf.header.frame_id == FRAME_MAP and tf.child_frame_id == FRAME_ODOM:
            v = tf.transform.translation
            return np.array([v.x, v.y, v.z])
    return None


def setpoint_twist(
    t_capture_ns: int, v_ned: FloatArray, yaw_rate_ned: float
) -> Any:
    v = ned_to_enu(np.nan_to_num(v_ned, nan=0.0))
    wz = 0.0 if not math.isfinite(yaw_rate_ned) else -yaw_rate_ned  # NED down -> ENU up
    return _TwistStamped(
        header=_header(t_capture_ns, FRAME_MAP),
        twist=_Twist(
            linear=_Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2])),
            angular=_Vector3(x=0.0, y=0.0, z=float(wz)),
        ),
    )


def rgb_image(t_ns: int, frame_id: str, rgb: Any, what: str) -> Any:
    a = np.asarray(rgb)
    if a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8:
        raise RecordError(f"{what} must be an H×W×3 uint8 array, got {a.shape} {a.dtype}")
    h, w = a.shape[:2]
    return _Image(
        header=_header(t_ns, frame_id),
        height=h,
        width=w,
        encoding="rgb8",
        is_bigendian=0,
        step=w * 3,
        data=np.ascontiguousarray(a).reshape(-1),
    )


def depth_image(t_ns: int, frame_id: str, depth: Any, what: str) -> Any:
    a = np.asarray(depth)
    if a.ndim != 2 or a.dtype.kind != "f":
        raise RecordError(f"{what} must be an H×W float array (metres), got {a.shape} {a.dtype}")
    h, w = a.shape
    data = np.ascontiguousarray(a, dtype="<f4").view(np.uint8).reshape(-1)
    return _Image(
        header=_header(t_ns, frame_id),
        height=h,
        width=w,
        encoding="32FC1",
        is_bigendian=0,
        step=w * 4,
        data=data,
    )


def decode_image(msg: Any) -> NDArray[Any]:
    """An Image message as rgb uint8 H×W×3 (rgb8, bgr8, mono8) or float32 H×W (32FC1)."""
    h, w, enc = int(msg.height), int(msg.width), str(msg.encoding)
    raw = np.asarray(msg.data, dtype=np.uint8)
    step = int(msg.step)
    rows = raw[: h * step].reshape(h, step)
    if enc in ("rgb8", "bgr8"):
        img = rows[:, : w * 3].reshape(h, w, 3)
        return np.ascontiguousarray(img if enc == "rgb8" else img[:, :, ::-1])
    if enc == "mono8":
        return np.repeat(rows[:, :w, None], 3, axis=2)
    if enc == "32FC1":
        dt = ">f4" if msg.is_bigendian else "<f4"
        return rows[:, : w * 4].copy().view(dt).reshape(h, w).astype(np.float32)
    raise RecordError(f"image encoding {enc!r} is not supported (rgb8, bgr8, mono8, 32FC1)")


def string_msg(payload: dict[str, Any]) -> Any:
    return _String(data=json.dumps(json_safe(payload), allow_nan=False))


def float_msg(value: float) -> Any:
    return _Float64(data=float(value))


def json_safe(x: Any) -> Any:
    """NaN/inf -> None so the String payloads are strict JSON (Foxglove parses them)."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [json_safe(v) for v in x]
    if isinstance(x, np.generic):
        return json_safe(x.item())
    if isinstance(x, np.ndarray):
        return json_safe(x.tolist())
    return x


def json_float(x: Any) -> float:
    """Inverse of the NaN -> null mapping."""
    return math.nan if x is None else float(x)


def wrapped(a: float) -> float:
    return wrap_pi(a)
