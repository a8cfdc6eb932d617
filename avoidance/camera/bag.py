"""A rosbag2 (read with rosbags): /camera/left/image_raw, /camera/right/image_raw
(sensor_msgs/Image rgb8 or bgr8), optional /camera/left/depth, /camera/right/depth (32FC1).

Capture time is each message's header stamp. Images are grouped into frame sets in stamp
order: a set closes when an image of a camera/kind already in it arrives, or one stamped
more than ``group_window_ms`` after the set's first image.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from avoidance.camera.base import ENC_DEPTH32F, ENC_RGB8, FrameSet, Image
from avoidance.errors import CameraError, StreamEndedError

TOPICS = {
    "/camera/left/image_raw": (0, ENC_RGB8),
    "/camera/right/image_raw": (1, ENC_RGB8),
    "/camera/left/depth": (0, ENC_DEPTH32F),
    "/camera/right/depth": (1, ENC_DEPTH32F),
}


def image_from_msg(msg: Any, camera_id: int, kind: int, seq: int) -> Image:
    enc = str(getattr(msg, "encoding", ""))
    h, w = int(getattr(msg, "height", 0)), int(getattr(msg, "width", 0))
    stamp = msg.header.stamp
    t = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
    raw = np.asarray(msg.data, dtype=np.uint8)
    if kind == ENC_RGB8:
        if enc not in ("rgb8", "bgr8"):
            raise CameraError(f"bag image camera {camera_id}: encoding '{enc}', expected rgb8 or bgr8")
        rgb = raw.reshape(h, int(msg.step))[:, : w * 3].reshape(h, w, 3)
        if enc == "bgr8":
            rgb = rgb[:, :, ::-1]
        return Image(camera_id, seq, t, ENC_RGB8, np.ascontiguousarray(rgb))
    if enc != "32FC1":
        raise CameraError(f"bag depth camera {camera_id}: encoding '{enc}', expected 32FC1")
    dt = ">f4" if getattr(msg, "is_bigendian", 0) else "<f4"
    arr = raw.reshape(h, int(msg.step))[:, : w * 4].copy().view(dt).reshape(h, w)
    return Image(camera_id, seq, t, ENC_DEPTH32F, arr.astype(np.float32))


class BagSource:
    def __init__(self, path: str | Path, group_window_ms: float = 20.0) -> None:
        from rosbags.highlevel import AnyReader

        self.path = Path(path)
        try:
            self._reader = AnyReader([self.path])
            self._reader.open()
        except Exception as exc:  # rosbags raises its own error types per backend
            raise CameraError(f"bag:{path}: cannot open: {exc}") from exc
        conns = [c for c in self._reader.connections if c.topic in TOPICS]
        if not any(TOPICS[c.topic][1] == ENC_RGB8 for c in conns):
            raise CameraError(f"bag:{path}: no /camera/left/image_raw or /camera/right/image_raw topic")
        self._window_ns = int(group_window_ms * 1e6)
        self._sets = self._iter_sets(conns)

    def _iter_images(self, conns: Sequence[Any]) -> Iterator[Image]:
        items = []
        for conn, _t, raw in self._reader.messages(connections=conns):  # type: ignore[arg-type]
            cam, kind = TOPICS[conn.topic]
            msg = self._reader.deserialize(raw, conn.msgtype)
            items.append(image_from_msg(msg, cam, kind, 0))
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
