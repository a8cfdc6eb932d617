"""Two live cameras through OpenCV VideoCapture (how the stack runs on the drone).

Each side is a device index (``0``) or a capture pipeline string (GStreamer etc.). Capture
time is ``time.monotonic_ns()`` at grab, relative to when the source opened; both cameras
are grabbed first and retrieved after, to keep the pair close in time.
"""

from __future__ import annotations

import time

import cv2

from avoidance.camera.base import ENC_RGB8, FrameSet, Image
from avoidance.errors import CameraError


class OpenCvSource:
    def __init__(self, left: str, right: str) -> None:
        self._caps = []
        for name, spec in (("left", left), ("right", right)):
            cap = cv2.VideoCapture(int(spec)) if spec.strip().isdigit() else cv2.VideoCapture(spec)
            if not cap.isOpened():
                raise CameraError(f"opencv {name} camera '{spec}': cannot open")
            self._caps.append(cap)
        self._t0 = time.monotonic_ns()
        self._seq = 0

    def read(self, timeout_s: float) -> FrameSet | None:
        fs = FrameSet(seq=self._seq)
        grabbed = []
        for cap in self._caps:
            ok = cap.grab()
            grabbed.append((ok, time.monotonic_ns() - self._t0))
        for cam_id, (cap, (ok, t)) in enumerate(zip(self._caps, grabbed, strict=True)):
            if not ok:
                continue  # a dropped camera is absent from the set
            ok, bgr = cap.retrieve()
            if ok and bgr is not None:
                fs.add(Image(cam_id, self._seq, t, ENC_RGB8, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)))
        self._seq += 1
        if not fs.rgb:
            fs.marker_time_ns = time.monotonic_ns() - self._t0
        return fs

    def ack(self, fs: FrameSet, answered: bool) -> None:
        return None

    def close(self) -> None:
        for cap in self._caps:
            cap.release()
