"""Bags written the way a real drone's drivers write them (rosbags only, nothing of hil/):
stereo images under driver topic names, raw (bgr8, rgb8, mono8) or CompressedImage
(JPEG/PNG) on ``<topic>/compressed``, CameraInfo beside them and the camera-to-camera
transform on /tf_static, in sqlite3 or MCAP storage, stamped in epoch time."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

TS = get_typestore(Stores.ROS2_HUMBLE)
EPOCH_NS = 1_734_000_000_000_000_000  # Dec 2024: does not fit MAVLink's 32-bit milliseconds


def scene(cam: int, k: int, w: int, h: int) -> np.ndarray:
    """RGB pixels, a pure function of (cam, k): a textured ground and a few dark 'trunks'."""
    rng = np.random.default_rng(1000 * cam + k)
    img = np.zeros((h, w, 3), dtype=np.uint8)
    img[: h // 2] = (170, 200, 230)  # sky
    img[h // 2 :] = (90, 120, 60)  # ground
    img = np.clip(img.astype(int) + rng.integers(-25, 25, size=img.shape), 0, 255).astype(np.uint8)
    for j in range(3):
        x0 = int((0.2 + 0.3 * j) * w + 2 * k) % w
        img[h // 6 :, x0 : x0 + w // 16] = (60, 40, 30)
    return img


def _stamp(t_ns: int):  # noqa: ANN202 - rosbags' generated type
    return TS.types["builtin_interfaces/msg/Time"](sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)


def _header(t_ns: int, frame: str):  # noqa: ANN202
    return TS.types["std_msgs/msg/Header"](stamp=_stamp(t_ns), frame_id=frame)


def _image(t_ns: int, frame: str, rgb: np.ndarray, encoding: str):  # noqa: ANN202
    h, w = rgb.shape[:2]
    if encoding == "mono8":
        data = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        step = w
    elif encoding == "bgr8":
        data, step = rgb[:, :, ::-1], 3 * w
    else:
        data, step = rgb, 3 * w
    return TS.types["sensor_msgs/msg/Image"](
        header=_header(t_ns, frame), height=h, width=w, encoding=encoding, is_bigendian=0, step=step,
        data=np.ascontiguousarray(data).reshape(-1),
    )


def _compressed(t_ns: int, frame: str, rgb: np.ndarray, fmt: str):  # noqa: ANN202
    ok, buf = cv2.imencode(".jpg" if fmt == "jpeg" else ".png", rgb[:, :, ::-1])
    assert ok
    return TS.types["sensor_msgs/msg/CompressedImage"](
        header=_header(t_ns, frame), format=f"rgb8; {fmt} compressed bgr8", data=buf.reshape(-1)
    )


def camera_info(t_ns: int, frame: str, w: int, h: int, hfov_deg: float):  # noqa: ANN202
    fx = (w / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    k = np.array([fx, 0, (w - 1) / 2, 0, fx, (h - 1) / 2, 0, 0, 1], dtype=np.float64)
    p = np.array([fx, 0, (w - 1) / 2, 0, 0, fx, (h - 1) / 2, 0, 0, 0, 1, 0], dtype=np.float64)
    roi = TS.types["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    return TS.types["sensor_msgs/msg/CameraInfo"](
        header=_header(t_ns, frame), height=h, width=w, distortion_model="plumb_bob", d=np.zeros(5),
        k=k, r=np.eye(3).reshape(-1), p=p, binning_x=0, binning_y=0, roi=roi,
    )


def tf_left_right(t_ns: int, left: str, right: str, yaw_deg: float, baseline_m: float):  # noqa: ANN202
    """The right optical frame in the left one: rotated by 2·yaw about the optical y axis
    (the right camera looks further right), shifted by the baseline along optical x."""
    a = math.radians(2 * yaw_deg)  # right yawed clockwise seen from above = +a about optical y (down)
    q = (0.0, math.sin(a / 2), 0.0, math.cos(a / 2))
    half = math.radians(yaw_deg)
    # centres: left at body y=+b/2, right at y=-b/2; in the left optical frame (x right)
    tx, tz = baseline_m * math.cos(half), -baseline_m * math.sin(half)
    v3 = TS.types["geometry_msgs/msg/Vector3"](x=tx, y=0.0, z=tz)
    rot = TS.types["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])
    tfm = TS.types["geometry_msgs/msg/Transform"](translation=v3, rotation=rot)
    st = TS.types["geometry_msgs/msg/TransformStamped"](header=_header(t_ns, left), child_frame_id=right, transform=tfm)
    return TS.types["tf2_msgs/msg/TFMessage"](transforms=[st])


def write_camera_bag(
    path: Path,
    *,
    storage: str = "sqlite3",
    encoding: str = "bgr8",
    compressed: str | None = None,
    n: int = 30,
    size: tuple[int, int] = (160, 120),
    left_topic: str = "/stereo/left/image_raw",
    right_topic: str = "/stereo/right/image_raw",
    with_info: bool = True,
    with_tf: bool = True,
    period_ns: int = 100_000_000,
    skew_ns: int = 3_000_000,
) -> Path:
    """``n`` stereo pairs at ``period_ns``; the right image is ``skew_ns`` after the left."""
    w, h = size
    plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
    img_type = "sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image"
    suffix = "/compressed" if compressed else ""
    frames = {"left": "stereo_left_optical", "right": "stereo_right_optical"}
    with Writer(path, version=8, storage_plugin=plugin) as wr:
        img_conn = {cam: wr.add_connection(t + suffix, img_type, typestore=TS)
                    for cam, t in (("left", left_topic), ("right", right_topic))}
        info_conn = ({cam: wr.add_connection(t.rsplit("/", 1)[0] + "/camera_info", "sensor_msgs/msg/CameraInfo",
                                             typestore=TS) for cam, t in (("left", left_topic), ("right", right_topic))}
                     if with_info else {})
        if with_tf:
            tf_conn = wr.add_connection("/tf_static", "tf2_msgs/msg/TFMessage", typestore=TS)
            msg = tf_left_right(EPOCH_NS, frames["left"], frames["right"], 15.0, 0.12)
            wr.write(tf_conn, EPOCH_NS, TS.serialize_cdr(msg, "tf2_msgs/msg/TFMessage"))
        for k in range(n):
            for i, cam in enumerate(("left", "right")):
                t = EPOCH_NS + 50_000_000 + k * period_ns + i * skew_ns
                rgb = scene(i, k, w, h)
                if compressed:
                    msg = _compressed(t, frames[cam], rgb, compressed)
                else:
                    msg = _image(t, frames[cam], rgb, encoding)
                wr.write(img_conn[cam], t, TS.serialize_cdr(msg, img_type))
                if cam in info_conn:
                    ci = camera_info(t, frames[cam], w, h, 82.0)
                    wr.write(info_conn[cam], t, TS.serialize_cdr(ci, "sensor_msgs/msg/CameraInfo"))
    return path
