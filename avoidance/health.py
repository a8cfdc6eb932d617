"""Frame health for degraded operation.

An rgb image is a *dropout* when it is absent, frozen (capture time not newer than the
camera's last good image, or byte-identical content), garbage (constant: grey std below
``garbage_min_std``; noise: neighbour-pixel correlation below ``garbage_min_autocorr``),
or out of sync (the pair's capture times differ by more than ``sync_tolerance_ms``: the
OLDER image is dropped). The stack flies on what is left; with both cameras bad for longer
than ``dropout_timeout_s`` of capture time it is *critical*.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, field

import cv2
import numpy as np

from avoidance.camera.base import FrameSet, Image
from avoidance.config import HealthConfig


def garbage_reason(rgb: np.ndarray, cfg: HealthConfig) -> str | None:
    grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY) if rgb.ndim == 3 else rgb
    small = grey.astype(np.float32)
    std = float(small.std())
    if std < cfg.garbage_min_std:
        return f"constant (std {std:.2f})"
    a, b = small[:, :-1].ravel(), small[:, 1:].ravel()
    a = a - a.mean()
    b = b - b.mean()
    den = float(np.sqrt(np.dot(a, a) * np.dot(b, b)))
    corr = float(np.dot(a, b)) / den if den > 0 else 0.0
    if corr < cfg.garbage_min_autocorr:
        return f"noise (neighbour correlation {corr:.2f})"
    return None


@dataclass
class CameraHealth:
    last_good_ns: int | None = None
    last_time_ns: int | None = None
    last_crc: int | None = None
    reason: str = "never seen"


@dataclass
class HealthReport:
    good: dict[int, Image]
    reasons: dict[int, str]  # camera id -> why it is a dropout this frame
    critical: bool


@dataclass
class FrameHealthMonitor:
    cfg: HealthConfig
    cams: dict[int, CameraHealth] = field(default_factory=lambda: {0: CameraHealth(), 1: CameraHealth()})
    start_ns: int | None = None

    def check(self, fs: FrameSet, now_ns: int | None = None) -> HealthReport:
        now = fs.capture_time_ns if now_ns is None else now_ns
        if self.start_ns is None:
            self.start_ns = now
        good: dict[int, Image] = {}
        reasons: dict[int, str] = {}
        for cam_id, st in self.cams.items():
            im = fs.rgb.get(cam_id)
            if im is None:
                reasons[cam_id] = "missing"
                continue
            crc = zlib.crc32(np.ascontiguousarray(im.data).data)
            why: str | None = None
            if st.last_time_ns is not None and im.capture_time_ns <= st.last_time_ns:
                why = "frozen (capture time not advancing)"
            elif st.last_crc is not None and crc == st.last_crc:
                why = "frozen (identical content)"
            else:
                why = garbage_reason(im.data, self.cfg)
                if why is not None:
                    why = "garbage: " + why
            st.last_time_ns = max(im.capture_time_ns, st.last_time_ns or im.capture_time_ns)
            st.last_crc = crc
            if why is None:
                good[cam_id] = im
            else:
                reasons[cam_id] = why
        if len(good) == 2:
            tl, tr = good[0].capture_time_ns, good[1].capture_time_ns
            if abs(tl - tr) > self.cfg.sync_tolerance_ms * 1e6:
                old = 0 if tl < tr else 1
                reasons[old] = f"out of sync ({abs(tl - tr) / 1e6:.1f} ms)"
                del good[old]
        for cam_id, im in good.items():
            self.cams[cam_id].last_good_ns = im.capture_time_ns
        return HealthReport(good, reasons, self.is_critical(now))

    def is_critical(self, now_ns: int) -> bool:
        """Both cameras without a good image for longer than the dropout timeout."""
        lasts = [c.last_good_ns for c in self.cams.values() if c.last_good_ns is not None]
        ref = max(lasts) if lasts else (self.start_ns if self.start_ns is not None else now_ns)
        return (now_ns - ref) >= self.cfg.dropout_timeout_s * 1e9
