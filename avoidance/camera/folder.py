"""A folder of image pairs: ``left_<seq>.png`` / ``right_<seq>.png`` (either may be missing:
a dropout), optional ground-truth depth ``left_<seq>.depth.npy`` / ``right_<seq>.depth.npy``
(float32 metres). Capture time is ``seq / fps`` seconds (``folder:PATH?fps=N``, default 10).
"""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np

from avoidance.camera.base import ENC_DEPTH32F, ENC_RGB8, FrameSet, Image
from avoidance.errors import CameraError, StreamEndedError

_NAME = re.compile(r"^(left|right)_(\d+)\.png$")


class FolderSource:
    def __init__(self, path: str | Path, fps: float = 10.0) -> None:
        self.path = Path(path)
        if not self.path.is_dir():
            raise CameraError(f"folder:{path}: not a folder")
        if fps <= 0:
            raise CameraError(f"folder:{path}: fps must be > 0, got {fps}")
        seqs: set[int] = set()
        for f in self.path.iterdir():
            m = _NAME.match(f.name)
            if m:
                seqs.add(int(m.group(2)))
        if not seqs:
            raise CameraError(f"folder:{path}: no left_<n>.png / right_<n>.png images")
        self._seqs = sorted(seqs)
        self._i = 0
        self._period_ns = int(round(1e9 / fps))

    def read(self, timeout_s: float) -> FrameSet | None:
        if self._i >= len(self._seqs):
            raise StreamEndedError(f"folder:{self.path}: no more images")
        seq = self._seqs[self._i]
        self._i += 1
        t = seq * self._period_ns
        fs = FrameSet(seq=seq, marker_time_ns=t)
        for cam_id, side in ((0, "left"), (1, "right")):
            p = self.path / f"{side}_{seq}.png"
            if p.exists():
                bgr = cv2.imread(str(p), cv2.IMREAD_COLOR)
                if bgr is None:
                    raise CameraError(f"{p}: not a readable image")
                fs.add(Image(cam_id, seq, t, ENC_RGB8, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)))
            d = self.path / f"{side}_{seq}.depth.npy"
            if d.exists():
                fs.add(Image(cam_id, seq, t, ENC_DEPTH32F, np.load(d).astype(np.float32)))
        return fs

    def ack(self, fs: FrameSet, answered: bool) -> None:
        return None

    def close(self) -> None:
        return None
