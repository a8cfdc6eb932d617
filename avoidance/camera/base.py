"""The camera-source interface: every source yields ``FrameSet``s of ``Image``s.

Each image carries its camera id (0 left, 1 right), the frame-set sequence number and the
capture time in integer nanoseconds (sim time for the harness and bags; the source's
monotonic clock for live cameras).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from avoidance.errors import CameraError

ENC_RGB8 = 0
ENC_DEPTH32F = 1


@dataclass(frozen=True)
class Image:
    camera_id: int
    seq: int
    capture_time_ns: int
    encoding: int  # ENC_RGB8 (HxWx3 uint8) or ENC_DEPTH32F (HxW float32 metres)
    data: np.ndarray


@dataclass
class FrameSet:
    """The images of one capture; a dropped camera is simply absent."""

    seq: int
    rgb: dict[int, Image] = field(default_factory=dict)
    depth: dict[int, Image] = field(default_factory=dict)
    marker_time_ns: int | None = None  # capture time of an image-less set (all cameras dropped)
    want_view: bool = False  # the producer asks for the stack's view of this set (avoidance.view)

    @property
    def capture_time_ns(self) -> int:
        """The set's clock: the newest capture time among its images (else the marker's, else 0)."""
        times = [im.capture_time_ns for im in (*self.rgb.values(), *self.depth.values())]
        if times:
            return max(times)
        return self.marker_time_ns or 0

    def add(self, im: Image) -> None:
        if im.encoding == ENC_RGB8:
            self.rgb[im.camera_id] = im
        elif im.encoding == ENC_DEPTH32F:
            self.depth[im.camera_id] = im
        else:
            raise CameraError(f"frame seq {im.seq}: unknown encoding {im.encoding}")


class CameraSource(Protocol):
    def read(self, timeout_s: float) -> FrameSet | None:
        """The next frame set, None if none came within ``timeout_s`` (wall).

        Raises StreamEndedError when the source has ended for good.
        """
        ...

    def ack(self, fs: FrameSet, answered: bool) -> None:
        """Tell the producer this set was answered (setpoint sent) or skipped. Exactly once per set."""
        ...

    def close(self) -> None: ...


def open_source(spec: str, *, depth_required: bool = False) -> CameraSource:
    """``tcp://HOST:PORT`` | ``opencv:A,B`` | ``bag:PATH[?left=TOPIC&right=TOPIC]`` | ``folder:PATH[?fps=N]``."""
    if spec.startswith("tcp://"):
        from avoidance.camera.tcp import TcpFrameSource

        hostport = spec[len("tcp://") :]
        host, _, port = hostport.rpartition(":")
        if not host or not port.isdigit():
            raise CameraError(f"--camera {spec}: expected tcp://HOST:PORT")
        return TcpFrameSource(host, int(port))
    if spec.startswith("opencv:"):
        from avoidance.camera.opencv_source import OpenCvSource

        parts = spec[len("opencv:") :].split(",")
        if len(parts) != 2:
            raise CameraError(f"--camera {spec}: expected opencv:LEFT,RIGHT (indices or pipelines)")
        return OpenCvSource(parts[0], parts[1])
    if spec.startswith("bag:"):
        from avoidance.camera.bag import BagSource

        return BagSource(spec[len("bag:") :])
    if spec.startswith("folder:"):
        from avoidance.camera.folder import FolderSource

        path, _, query = spec[len("folder:") :].partition("?")
        fps = 10.0
        if query:
            key, _, val = query.partition("=")
            if key != "fps":
                raise CameraError(f"--camera {spec}: unknown option '{key}' (expected fps=N)")
            try:
                fps = float(val)
            except ValueError as exc:
                raise CameraError(f"--camera {spec}: fps must be a number, got '{val}'") from exc
        return FolderSource(path, fps=fps)
    raise CameraError(f"--camera {spec}: unknown source (tcp://HOST:PORT, opencv:A,B, bag:PATH, folder:PATH)")
