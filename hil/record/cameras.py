"""The camera topics of any rosbag2 (ours, or one written by a real drone's drivers).

- Topics: the user names them (``CameraTopics``: ``--left-topic``/``--right-topic`` or a small
  YAML with the same keys). A name matches a topic of the bag exactly, or that name plus
  ``/compressed`` (the image_transport convention), so ``/camera/left/image_raw`` finds
  ``/camera/left/image_raw/compressed``. When a name matches nothing, the error lists the
  bag's image topics.
- Messages: sensor_msgs/Image (``rgb8``, ``bgr8``, ``mono8``; ``32FC1`` for depth) and
  sensor_msgs/CompressedImage (JPEG or PNG, decoded with OpenCV). Mono images are replicated
  to three channels: the stack's network and superpixels take RGB, and grey-as-RGB is what
  a colour network sees of a grey scene.
- Storage: whatever rosbags reads (rosbag2 sqlite3 and MCAP), through ``AnyReader``.
- Calibration: each camera's sensor_msgs/CameraInfo (``<image topic's folder>/camera_info``
  unless named) gives the intrinsics and lens (plumb_bob or equidistant); ``/tf_static``
  gives the camera-to-camera transform. The pair is placed in the body frame as
  ``vehicle.calibration_io.place_pair`` places a Kalibr or ROS pair: the mean optical axis
  along body +x, the baseline level, the midpoint of the optical centres at the body origin.
  A bag whose cameras are mounted otherwise (tilted, off-centre) needs ``--calibration``.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, ValidationError

from hil.record import topics as tp
from hil.record.errors import RecordError

T_COMPRESSED = "sensor_msgs/msg/CompressedImage"
T_CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
IMAGE_TYPES = (tp.T_IMAGE, T_COMPRESSED)


class CameraTopics(BaseModel):
    """Which topics of a bag hold the cameras (and, optionally, depth and CameraInfo)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    left: str = tp.IMAGE_TOPICS[("left", "rgb")]
    right: str = tp.IMAGE_TOPICS[("right", "rgb")]
    left_depth: str | None = None
    right_depth: str | None = None
    left_info: str | None = None
    right_info: str | None = None

    def image_topics(self) -> dict[tuple[str, str], str]:
        out = {("left", "rgb"): self.left, ("right", "rgb"): self.right}
        if self.left_depth:
            out[("left", "depth")] = self.left_depth
        if self.right_depth:
            out[("right", "depth")] = self.right_depth
        return out

    def info_topic(self, cam: str, image_topic: str) -> str:
        given = self.left_info if cam == "left" else self.right_info
        if given:
            return given
        base = image_topic.removesuffix("/compressed")
        return base.rsplit("/", 1)[0] + "/camera_info"


#: Our own bags: the fixed topics of hil.record.topics, depth included.
DEFAULT_TOPICS = CameraTopics(
    left_depth=tp.IMAGE_TOPICS[("left", "depth")], right_depth=tp.IMAGE_TOPICS[("right", "depth")]
)


def load_camera_topics(path: Path | str) -> CameraTopics:
    """A topics YAML (keys ``left``, ``right``, optional ``left_depth``, ``right_depth``,
    ``left_info``, ``right_info``); errors name the file and the key."""
    p = Path(path)
    try:
        raw = yaml.safe_load(p.read_text(encoding="utf-8"))
    except OSError as err:
        raise RecordError(f"{p}: cannot read the topics file: {err}") from err
    except yaml.YAMLError as err:
        raise RecordError(f"{p}: not valid YAML: {err}") from err
    if not isinstance(raw, dict):
        raise RecordError(f"{p}: expected a mapping with keys left, right (and optional *_depth, *_info)")
    try:
        return CameraTopics.model_validate(raw)
    except ValidationError as err:
        msgs = "; ".join(f"key '{'.'.join(str(x) for x in e['loc']) or '<root>'}': {e['msg']}" for e in err.errors())
        raise RecordError(f"{p}: {msgs}") from err


def camera_topics(
    *, left: str | None = None, right: str | None = None, topics_file: Path | str | None = None
) -> CameraTopics | None:
    """The user's choice of topics (flags over the file); None when nothing was given."""
    if left is None and right is None and topics_file is None:
        return None
    base = load_camera_topics(topics_file) if topics_file is not None else CameraTopics()
    upd = {k: v for k, v in (("left", left), ("right", right)) if v is not None}
    return base.model_copy(update=upd)


@dataclass(frozen=True)
class ResolvedTopic:
    camera_id: int
    kind: str  # "rgb" | "depth"
    topic: str
    msgtype: str


def resolve_topics(connections: Mapping[str, str], topics: CameraTopics, where: str) -> dict[str, ResolvedTopic]:
    """Bag topic -> what it carries, for the user's names (exact, else ``NAME/compressed``).

    ``connections``: the bag's topic -> message type. Depth topics are optional; a missing
    left or right camera is an error listing the bag's image topics.
    """
    out: dict[str, ResolvedTopic] = {}
    missing: list[str] = []
    for (cam, kind), name in topics.image_topics().items():
        found = None
        for cand in (name, name.rstrip("/") + "/compressed"):
            if connections.get(cand) in IMAGE_TYPES:
                found = cand
                break
        if found is None:
            if kind == "rgb":
                bad = connections.get(name)
                missing.append(f"{cam} camera '{name}'" + (f" (is {bad}, not an image)" if bad else ""))
            continue
        out[found] = ResolvedTopic(tp.CAMERA_IDS[cam], kind, found, connections[found])
    if missing:
        have = sorted(f"{t} ({m.rsplit('/', 1)[-1]})" for t, m in connections.items() if m in IMAGE_TYPES)
        listing = ", ".join(have) if have else "none"
        raise RecordError(
            f"{where}: no image topic for the {' and '.join(missing)}; the bag's image topics: {listing} "
            "(name them with --left-topic/--right-topic or --topics FILE)"
        )
    return out


def decode_camera_msg(msg: Any, msgtype: str, what: str) -> NDArray[Any]:
    """An Image or CompressedImage as RGB uint8 H×W×3 (mono replicated), or 32FC1 float32 H×W."""
    if msgtype == T_COMPRESSED:
        buf = np.asarray(msg.data, dtype=np.uint8)
        img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED) if buf.size else None
        if img is None:
            raise RecordError(f"{what}: CompressedImage (format '{msg.format}') is not a JPEG or PNG OpenCV can decode")
        if img.dtype != np.uint8:
            raise RecordError(f"{what}: CompressedImage decodes to {img.dtype}, expected 8-bit (JPEG or PNG)")
        if img.ndim == 2:
            return np.repeat(img[:, :, None], 3, axis=2)
        if img.shape[2] == 4:
            img = img[:, :, :3]
        # OpenCV decodes to BGR whatever the format string says about the original encoding
        return np.ascontiguousarray(img[:, :, ::-1])
    if msgtype == tp.T_IMAGE:
        try:
            return tp.decode_image(msg)
        except RecordError as err:
            raise RecordError(f"{what}: {err}") from err
    raise RecordError(f"{what}: message type {msgtype} is not an image")


CameraFrames = tuple[int, int, dict[int, NDArray[Any]], dict[int, NDArray[Any]]]


def pair_frames(
    images: Iterator[tuple[int, int, str, NDArray[Any]]], sync_tolerance_ns: int
) -> Iterator[CameraFrames]:
    """Group (stamp, camera id, kind, array) — in stamp order — into frame sets.

    An image joins the open set when it is within ``sync_tolerance_ns`` of the set's first
    stamp and its slot is still free; else the set closes. Sets are numbered 0, 1, 2, ...
    and stamped with their first image's stamp.
    """
    seq = 0
    cur: dict[tuple[int, str], NDArray[Any]] = {}
    t0 = 0
    for t, cam, kind, arr in images:
        if cur and ((cam, kind) in cur or t - t0 > sync_tolerance_ns):
            yield _frames(seq, t0, cur)
            seq += 1
            cur = {}
        if not cur:
            t0 = t
        cur[(cam, kind)] = arr
    if cur:
        yield _frames(seq, t0, cur)


def _frames(seq: int, t: int, cur: dict[tuple[int, str], NDArray[Any]]) -> CameraFrames:
    rgb = {c: a for (c, k), a in cur.items() if k == "rgb"}
    dep = {c: a for (c, k), a in cur.items() if k == "depth"}
    return seq, t, rgb, dep


# ----------------------------------------------------------------------------- calibration


def _tf_matrix(tf: Any) -> NDArray[np.float64]:
    q = tf.transform.rotation
    v = tf.transform.translation
    x, y, z, w = float(q.x), float(q.y), float(q.z), float(q.w)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not n > 0:
        raise RecordError(f"/tf_static {tf.header.frame_id} -> {tf.child_frame_id}: zero quaternion")
    x, y, z, w = x / n, y / n, z / n, w / n
    m = np.eye(4)
    m[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    m[:3, 3] = [float(v.x), float(v.y), float(v.z)]
    return m


def static_transform(tfs: list[Any], target: str, source: str) -> NDArray[np.float64] | None:
    """4×4 pose of frame ``source`` in frame ``target`` (p_target = T @ p_source) from a
    list of TransformStamped, walking the tree both ways; None when they are not connected."""
    edges: dict[str, list[tuple[str, NDArray[np.float64]]]] = {}
    for tf in tfs:
        parent, child = str(tf.header.frame_id).lstrip("/"), str(tf.child_frame_id).lstrip("/")
        m = _tf_matrix(tf)  # pose of child in parent
        edges.setdefault(parent, []).append((child, m))
        edges.setdefault(child, []).append((parent, np.asarray(np.linalg.inv(m), dtype=np.float64)))
    target, source = target.lstrip("/"), source.lstrip("/")
    # BFS from target: T_target_frame for every reachable frame
    seen: dict[str, NDArray[np.float64]] = {target: np.eye(4)}
    todo = deque([target])
    while todo:
        f = todo.popleft()
        for g, m in edges.get(f, []):
            if g not in seen:
                seen[g] = seen[f] @ m
                todo.append(g)
    return seen.get(source)


def rig_from_camera_info(
    info: Mapping[str, Any], t_left_right: NDArray[np.float64], name: str = "bag"
) -> dict[str, Any]:
    """A rig calibration dict (the file format the stack reads) from the two CameraInfo
    messages and the pose of the right optical frame in the left one; the pair is placed in
    the body as ``vehicle.calibration_io`` places a Kalibr or ROS pair (see the module
    docstring), its midpoint at the body origin."""
    from vehicle.calibration_io import fov_deg, place_pair
    from vehicle.errors import ConfigError
    from vehicle.lens import N_COEFFS
    from vehicle.rig import CameraCalibration, RigCalibration

    left, right = info["left"], info["right"]
    w, h = int(left.width), int(left.height)
    if (int(right.width), int(right.height)) != (w, h):
        raise RecordError(
            f"CameraInfo: left is {w}x{h}, right {int(right.width)}x{int(right.height)}; the stack needs one size"
        )
    r_lr, c_r = t_left_right[:3, :3], t_left_right[:3, 3]
    try:
        t_bl, t_br = place_pair(r_lr.T, -r_lr.T @ c_r, (0.0, 0.0, 0.0), 0.0)
    except ConfigError as err:
        raise RecordError(f"/tf_static: {err}") from err
    cams = {}
    for cam, msg, t_bc in (("left", left, t_bl), ("right", right, t_br)):
        k = np.asarray(msg.k, dtype=float).reshape(3, 3)
        if not (k[0, 0] > 0 and k[1, 1] > 0):
            raise RecordError(f"CameraInfo of the {cam} camera: K has no focal length ({k.ravel().tolist()})")
        d = np.asarray(msg.d, dtype=float).ravel()
        model = str(msg.distortion_model or "plumb_bob")
        if model == "rational_polynomial" and not d[5:].any():
            model = "plumb_bob"  # the rational terms are zero: the same lens
        if model not in N_COEFFS:
            raise RecordError(f"CameraInfo of the {cam} camera: distortion model '{model}' "
                              f"(expected one of {sorted(N_COEFFS)})")
        n = N_COEFFS[model]
        coeffs = np.concatenate([d, np.zeros(max(0, n - d.size))])[:n]
        hf, vf = fov_deg(k, model, coeffs, w, h)
        cams[cam] = CameraCalibration(k, coeffs, hf, vf, t_bc, model)
    return RigCalibration(name, w, h, cams).to_dict()


# ----------------------------------------------------------------------------- reading


class CameraBag:
    """The cameras of a rosbag2 (sqlite3 or MCAP) under the user's topic names."""

    def __init__(self, bag_dir: Path | str, topics: CameraTopics) -> None:
        from rosbags.highlevel import AnyReader

        self.path = Path(bag_dir)
        self.topics = topics
        try:
            self._reader = AnyReader([self.path], default_typestore=tp.TYPESTORE)
            self._reader.open()
        except Exception as err:  # rosbags raises its own error types per storage backend
            raise RecordError(f"{self.path}: cannot open the bag: {err}") from err
        self.connections = {c.topic: c.msgtype for c in self._reader.connections}
        self.resolved = resolve_topics(self.connections, topics, str(self.path))

    def close(self) -> None:
        self._reader.close()

    def __enter__(self) -> CameraBag:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _messages(self, topics: set[str]) -> Iterator[tuple[str, int, Any]]:
        conns = [c for c in self._reader.connections if c.topic in topics]
        for conn, t, raw in self._reader.messages(connections=conns):
            yield conn.topic, t, self._reader.deserialize(raw, conn.msgtype)

    def frames(self, sync_tolerance_ns: int) -> Iterator[CameraFrames]:
        """Frame sets in header-stamp order, left and right paired within ``sync_tolerance_ns``."""
        items: list[tuple[int, int, str, str, Any]] = []
        for topic, _t, msg in self._messages(set(self.resolved)):
            r = self.resolved[topic]
            items.append((tp.stamp_ns(msg.header), r.camera_id, r.kind, topic, msg))
        items.sort(key=lambda x: (x[0], x[2], x[1]))

        def decoded() -> Iterator[tuple[int, int, str, NDArray[Any]]]:
            for t, cam, kind, topic, msg in items:
                yield t, cam, kind, decode_camera_msg(msg, self.resolved[topic].msgtype, f"{topic} at {t} ns")

        return pair_frames(decoded(), sync_tolerance_ns)

    def calibration(self) -> dict[str, Any]:
        """The rig calibration from the bag's CameraInfo and /tf_static (module docstring);
        the error says which of them is missing."""
        rgb = {r.camera_id: r.topic for r in self.resolved.values() if r.kind == "rgb"}
        info_topics = {cam: self.topics.info_topic(cam, rgb[tp.CAMERA_IDS[cam]]) for cam in ("left", "right")}
        absent = [f"{cam} CameraInfo '{t}'" for cam, t in info_topics.items()
                  if self.connections.get(t) != T_CAMERA_INFO]
        info: dict[str, Any] = {}
        frame_ids: dict[str, str] = {}
        tfs: list[Any] = []
        want = set(info_topics.values()) | set(rgb.values()) | {tp.TOPIC_TF_STATIC}
        for topic, _t, msg in self._messages({t for t in want if t in self.connections}):
            if topic == tp.TOPIC_TF_STATIC:
                tfs.extend(msg.transforms)
                continue
            for cam, t in info_topics.items():
                if topic == t and cam not in info:
                    info[cam] = msg
                    if msg.header.frame_id:
                        frame_ids[cam] = str(msg.header.frame_id)
            for cam_id, t in rgb.items():
                cam = tp.CAMERA_NAMES[cam_id]
                if topic == t and cam not in frame_ids and msg.header.frame_id:
                    frame_ids[cam] = str(msg.header.frame_id)
        if absent:
            raise RecordError(f"{self.path}: no calibration in the bag: {' and '.join(absent)} not found; "
                              "pass --calibration FILE (or name the topics with --topics)")
        if len(frame_ids) < 2:
            raise RecordError(f"{self.path}: the camera messages name no frame_id, so /tf_static cannot place "
                              "the cameras; pass --calibration FILE")
        if not tfs:
            raise RecordError(f"{self.path}: no /tf_static in the bag (the camera-to-camera transform "
                              f"{frame_ids['left']} -> {frame_ids['right']}); pass --calibration FILE")
        t_lr = static_transform(tfs, frame_ids["left"], frame_ids["right"])
        if t_lr is None:
            raise RecordError(f"{self.path}: /tf_static does not connect {frame_ids['left']} and "
                              f"{frame_ids['right']}; pass --calibration FILE")
        return rig_from_camera_info(info, t_lr, name=f"bag:{self.path.name}")
