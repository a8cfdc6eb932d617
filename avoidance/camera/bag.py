"""A rosbag2 (sqlite3 or MCAP, read with rosbags) as the stack's camera source.

``--camera bag:PATH[?left=TOPIC&right=TOPIC&left_depth=TOPIC&right_depth=TOPIC&topics=FILE]``.
Without options the topics are ``/camera/left/image_raw``, ``/camera/right/image_raw``
and, when present, ``/camera/left/depth``, ``/camera/right/depth`` (the harness' bags);
``topics=FILE`` is a YAML mapping with the same keys. A name matches a topic exactly or that
name plus ``/compressed`` (image_transport). A camera topic that matches nothing is an error
listing the bag's image topics.

Messages: sensor_msgs/Image ``rgb8``, ``bgr8``, ``mono8`` (replicated to three channels:
the network and the superpixels take RGB), ``32FC1`` depth; sensor_msgs/CompressedImage
JPEG or PNG (decoded with OpenCV).

Capture time is each message's header stamp. Images are grouped into frame sets in stamp
order: a set closes when an image of a camera/kind already in it arrives, or one stamped
more than ``group_window_ms`` after the set's first image.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any
from urllib.parse import parse_qsl

import cv2
import numpy as np
import yaml

from avoidance.camera.base import ENC_DEPTH32F, ENC_RGB8, FrameSet, Image
from avoidance.errors import CameraError, StreamEndedError

T_IMAGE = "sensor_msgs/msg/Image"
T_COMPRESSED = "sensor_msgs/msg/CompressedImage"
IMAGE_TYPES = (T_IMAGE, T_COMPRESSED)
#: option key -> (camera id, kind, default topic, required)
SLOTS = {
    "left": (0, ENC_RGB8, "/camera/left/image_raw", True),
    "right": (1, ENC_RGB8, "/camera/right/image_raw", True),
    "left_depth": (0, ENC_DEPTH32F, "/camera/left/depth", False),
    "right_depth": (1, ENC_DEPTH32F, "/camera/right/depth", False),
}


def parse_bag_spec(spec: str) -> tuple[str, dict[str, str]]:
    """``PATH?key=value&...`` -> (PATH, topic per slot); ``topics=FILE`` is read here."""
    path, _, query = spec.partition("?")
    opts = dict(parse_qsl(query, keep_blank_values=True)) if query else {}
    names: dict[str, str] = {}
    if "topics" in opts:
        f = Path(opts.pop("topics"))
        try:
            raw = yaml.safe_load(f.read_text(encoding="utf-8"))
        except (OSError, yaml.YAMLError) as exc:
            raise CameraError(f"bag topics file {f}: cannot read: {exc}") from exc
        if not isinstance(raw, dict):
            raise CameraError(f"bag topics file {f}: expected a mapping with keys {', '.join(SLOTS)}")
        extra = sorted(set(raw) - set(SLOTS) - {"left_info", "right_info"})
        if extra:
            raise CameraError(f"bag topics file {f}: unknown key(s) {extra} (expected {', '.join(SLOTS)})")
        names.update({k: str(v) for k, v in raw.items() if k in SLOTS and v})
    unknown = sorted(set(opts) - set(SLOTS))
    if unknown:
        raise CameraError(f"--camera bag:{spec}: unknown option(s) {unknown} (expected {', '.join(SLOTS)}, topics)")
    names.update(opts)
    return path, names


def resolve(connections: Mapping[str, str], names: Mapping[str, str], where: str) -> dict[str, tuple[int, int, str]]:
    """Bag topic -> (camera id, kind, message type) for the slots' names (exact, else NAME/compressed)."""
    out: dict[str, tuple[int, int, str]] = {}
    missing = []
    for slot, (cam, kind, default, required) in SLOTS.items():
        name = names.get(slot, default)
        found = next((c for c in (name, name.rstrip("/") + "/compressed") if connections.get(c) in IMAGE_TYPES), None)
        if found is None:
            if required or slot in names:
                missing.append(f"{slot} '{name}'")
            continue
        out[found] = (cam, kind, connections[found])
    if missing:
        have = ", ".join(sorted(t for t, m in connections.items() if m in IMAGE_TYPES)) or "none"
        raise CameraError(f"{where}: no image topic for {' and '.join(missing)}; the bag's image topics: {have} "
                          "(name them: bag:PATH?left=TOPIC&right=TOPIC)")
    return out


def image_from_msg(msg: Any, msgtype: str, camera_id: int, kind: int, seq: int) -> Image:
    stamp = msg.header.stamp
    t = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
    if msgtype == T_COMPRESSED:
        if kind != ENC_RGB8:
            raise CameraError(f"bag camera {camera_id}: a CompressedImage cannot carry 32FC1 depth")
        buf = np.asarray(msg.data, dtype=np.uint8)
        img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED) if buf.size else None
        if img is None or img.dtype != np.uint8:
            raise CameraError(f"bag camera {camera_id}: CompressedImage '{msg.format}' is not an 8-bit JPEG or PNG")
        rgb = np.repeat(img[:, :, None], 3, axis=2) if img.ndim == 2 else img[:, :, 2::-1]
        return Image(camera_id, seq, t, ENC_RGB8, np.ascontiguousarray(rgb))
    enc = str(getattr(msg, "encoding", ""))
    h, w = int(getattr(msg, "height", 0)), int(getattr(msg, "width", 0))
    raw = np.asarray(msg.data, dtype=np.uint8)
    rows = raw[: h * int(msg.step)].reshape(h, int(msg.step))
    if kind == ENC_RGB8:
        if enc == "mono8":
            return Image(camera_id, seq, t, ENC_RGB8, np.ascontiguousarray(np.repeat(rows[:, :w, None], 3, axis=2)))
        if enc not in ("rgb8", "bgr8"):
            raise CameraError(f"bag image camera {camera_id}: encoding '{enc}', expected rgb8, bgr8 or mono8")
        rgb = rows[:, : w * 3].reshape(h, w, 3)
        if enc == "bgr8":
            rgb = rgb[:, :, ::-1]
        return Image(camera_id, seq, t, ENC_RGB8, np.ascontiguousarray(rgb))
    if enc != "32FC1":
        raise CameraError(f"bag depth camera {camera_id}: encoding '{enc}', expected 32FC1")
    dt = ">f4" if getattr(msg, "is_bigendian", 0) else "<f4"
    arr = rows[:, : w * 4].copy().view(dt).reshape(h, w)
    return Image(camera_id, seq, t, ENC_DEPTH32F, arr.astype(np.float32))


class BagSource:
    def __init__(self, spec: str | Path, group_window_ms: float = 20.0) -> None:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore

        path, names = parse_bag_spec(str(spec))
        self.path = Path(path)
        try:
            self._reader = AnyReader([self.path], default_typestore=get_typestore(Stores.ROS2_JAZZY))
            self._reader.open()
        except Exception as exc:  # rosbags raises its own error types per backend
            raise CameraError(f"bag:{path}: cannot open: {exc}") from exc
        self._topics = resolve({c.topic: c.msgtype for c in self._reader.connections}, names, f"bag:{path}")
        conns = [c for c in self._reader.connections if c.topic in self._topics]
        self._window_ns = int(group_window_ms * 1e6)
        self._sets = self._iter_sets(conns)

    def _iter_images(self, conns: Sequence[Any]) -> Iterator[Image]:
        items = []
        for conn, _t, raw in self._reader.messages(connections=conns):  # type: ignore[arg-type]
            cam, kind, msgtype = self._topics[conn.topic]
            msg = self._reader.deserialize(raw, conn.msgtype)
            items.append(image_from_msg(msg, msgtype, cam, kind, 0))
        items.sort(key=lambda im: (im.capture_time_ns, im.encoding, im.camera_id))
        yield from items

    def _iter_sets(self, conns: Sequence[Any]) -> Iterator[FrameSet]:
        seq = 0
        cur: FrameSet | None = None
        start = 0
        for im in self._iter_images(conns):
            full = cur is not None and (
                (im.camera_id in (cur.rgb if im.encoding == ENC_RGB8 else cur.depth))
                or im.capture_time_ns - start > self._window_ns
            )
            if cur is None or full:
                if cur is not None:
                    yield cur
                    seq += 1
                cur = FrameSet(seq=seq)
                start = im.capture_time_ns
            cur.add(Image(im.camera_id, seq, im.capture_time_ns, im.encoding, im.data))
        if cur is not None:
            yield cur

    def read(self, timeout_s: float) -> FrameSet | None:
        try:
            return next(self._sets)
        except StopIteration:
            raise StreamEndedError(f"bag:{self.path}: end of bag") from None

    def ack(self, fs: FrameSet, answered: bool) -> None:
        return None

    def close(self) -> None:
        self._reader.close()
