"""Fault injection on the stereo rig, between the renderer and the frame server.

Faults come from the scenario's timeline (onset and duration in sim time) and at run time from
MAV_CMD_INJECT_FAILURE. Camera units of MAV_CMD_INJECT_FAILURE (PX4 defines none for cameras;
ours lie above PX4's FAILURE_UNIT range):

=========  ====================  =============================================
unit       meaning               failure types (PX4's FAILURE_TYPE)
=========  ====================  =============================================
200        left camera           OK(0) clears, OFF(1), STUCK(2), GARBAGE(3),
201        right camera          WRONG(4) = desync (param3 = skew ms),
202        both cameras          SLOW(5)/DELAYED(6) = delayed (param3 = ms),
                                 INTERMITTENT(7) (param3 = drop rate 0..1)
=========  ====================  =============================================

Process faults (the stack killed or hung) use unit 103 (FAILURE_UNIT_SYSTEM_AVOIDANCE):
OFF kills the stack, STUCK hangs it (SIGSTOP).

Semantics of each kind, per camera:

- ``off``: the camera's image is absent from the frame set.
- ``stuck``: the last good image is sent again with the new capture time (identical content).
- ``garbage``: uniform noise (or all black) with the new capture time.
- ``delayed``: the image captured ``delay_ms`` earlier (nearest older capture), with its own
  old capture time.
- ``intermittent``: dropped with probability ``drop_rate`` per frame (seeded).
- ``desync``: the right image's header carries capture time + ``skew_ms``.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as M

from hil.frames_server import CAM_LEFT, CAM_RIGHT, ENC_DEPTH32F, ENC_RGB8, Image
from hil.scenario import Fault

UNIT_CAMERA_LEFT = 200
UNIT_CAMERA_RIGHT = 201
UNIT_CAMERA_BOTH = 202
CAMERA_UNITS = {UNIT_CAMERA_LEFT: ("left",), UNIT_CAMERA_RIGHT: ("right",), UNIT_CAMERA_BOTH: ("left", "right")}
UNIT_AVOIDANCE = M.FAILURE_UNIT_SYSTEM_AVOIDANCE  # 103: the stack process
STACK_KILL = M.FAILURE_TYPE_OFF  # on UNIT_AVOIDANCE: kill the stack
STACK_HANG = M.FAILURE_TYPE_STUCK  # on UNIT_AVOIDANCE: hang it (SIGSTOP)
FAILURE_TYPE_TO_KIND = {
    M.FAILURE_TYPE_OFF: "off",
    M.FAILURE_TYPE_STUCK: "stuck",
    M.FAILURE_TYPE_GARBAGE: "garbage",
    M.FAILURE_TYPE_WRONG: "desync",
    M.FAILURE_TYPE_SLOW: "delayed",
    M.FAILURE_TYPE_DELAYED: "delayed",
    M.FAILURE_TYPE_INTERMITTENT: "intermittent",
}
_CAM_NAMES = {CAM_LEFT: "left", CAM_RIGHT: "right"}


@dataclass
class ActiveFault:
    kind: str
    cameras: tuple[str, ...]
    start_ns: int
    end_ns: int | None
    delay_ms: float = 0.0
    drop_rate: float = 0.5
    skew_ms: float = 0.0
    garbage: str = "noise"
    source: str = "timeline"

    def active(self, t_ns: int) -> bool:
        return self.start_ns <= t_ns and (self.end_ns is None or t_ns < self.end_ns)


@dataclass
class _CamHistory:
    frames: deque[tuple[int, Image]] = field(default_factory=lambda: deque(maxlen=64))
    last_good: Image | None = None


class CameraFaultInjector:
    """Applies the active camera faults to each frame set (pure function of seed and sim time)."""

    def __init__(self, faults: list[Fault], seed: int, on_event: Callable[[int, str, str], None] | None = None) -> None:
        self._rng = np.random.default_rng([seed, 0xFA17])
        self.faults: list[ActiveFault] = []
        self.process_faults: list[ActiveFault] = []
        self._on_event = on_event
        self._history = {CAM_LEFT: _CamHistory(), CAM_RIGHT: _CamHistory()}
        self._announced: set[int] = set()
        for f in faults:
            start = round(f.at_s * 1e9)
            end = None if f.duration_s is None else start + round(f.duration_s * 1e9)
            cams = ("left", "right") if f.target == "both" else (f.target,)
            af = ActiveFault(f.kind, cams, start, end, f.delay_ms, f.drop_rate, f.skew_ms, f.garbage)
            (self.process_faults if f.kind in ("kill_stack", "hang_stack") else self.faults).append(af)

    def inject(self, t_ns: int, unit: int, failure_type: int, param3: float) -> bool:
        """Run-time injection (MAV_CMD_INJECT_FAILURE). False if the unit/type is not a camera fault."""
        cams = CAMERA_UNITS.get(unit)
        if cams is None:
            return False
        if failure_type == M.FAILURE_TYPE_OK:  # clear every fault on these cameras
            for f in self.faults:
                if f.active(t_ns) and set(f.cameras) & set(cams):
                    f.end_ns = t_ns
            self._event(t_ns, "fault_cleared", f"cameras {'+'.join(cams)} OK")
            return True
        kind = FAILURE_TYPE_TO_KIND.get(failure_type)
        if kind is None:
            return False
        f = ActiveFault(kind, cams, t_ns, None, source="mavlink")
        if kind == "delayed":
            f.delay_ms = param3 if param3 > 0 else 200.0
        elif kind == "intermittent":
            f.drop_rate = param3 if 0 < param3 <= 1 else 0.5
        elif kind == "desync":
            f.skew_ms = param3 if param3 != 0 else 50.0
        self.faults.append(f)
        return True

    def _event(self, t_ns: int, kind: str, text: str) -> None:
        if self._on_event is not None:
            self._on_event(t_ns, kind, text)

    def _announce(self, t_ns: int) -> None:
        for i, f in enumerate(self.faults):
            if i not in self._announced and f.active(t_ns):
                self._announced.add(i)
                dur = "" if f.end_ns is None else f" for {(f.end_ns - f.start_ns) / 1e9:.2f} s"
                self._event(t_ns, "fault", f"camera fault {f.kind} on {'+'.join(f.cameras)}{dur} ({f.source})")

    def apply(self, t_ns: int, images: list[Image]) -> list[Image]:
        """The images actually delivered for a capture at ``t_ns`` (rgb and matching depth)."""
        self._announce(t_ns)
        out: list[Image] = []
        by_cam: dict[int, list[Image]] = {}
        for img in images:
            by_cam.setdefault(img.camera_id, []).append(img)
        for cam, imgs in sorted(by_cam.items()):
            name = _CAM_NAMES.get(cam, "?")
            hist = self._history[cam] if cam in self._history else _CamHistory()
            rgb = next((i for i in imgs if i.encoding == ENC_RGB8), None)
            active = [f for f in self.faults if name in f.cameras and f.active(t_ns)]
            delivered: list[Image] | None = list(imgs)
            for f in active:
                if delivered is None:
                    break
                delivered = self._apply_one(f, t_ns, cam, delivered, hist)
            if rgb is not None:
                hist.frames.append((t_ns, rgb))
                if not active:
                    hist.last_good = rgb
            if delivered:
                out.extend(delivered)
        return out

    def _apply_one(self, f: ActiveFault, t_ns: int, cam: int, imgs: list[Image], hist: _CamHistory) -> list[Image] | None:
        if f.kind == "off":
            return None
        if f.kind == "intermittent":
            return None if self._rng.random() < f.drop_rate else imgs
        if f.kind == "stuck":
            frozen = hist.last_good if hist.last_good is not None else imgs[0]
            return [Image(cam, ENC_RGB8, frozen.data)] + [i for i in imgs if i.encoding == ENC_DEPTH32F]
        if f.kind == "garbage":
            rgb0 = next((i for i in imgs if i.encoding == ENC_RGB8), imgs[0])
            if f.garbage == "black":
                data = np.zeros_like(rgb0.data)
            else:
                data = self._rng.integers(0, 256, size=rgb0.data.shape, dtype=np.uint8)
            return [Image(cam, ENC_RGB8, data)]
        if f.kind == "delayed":
            target = t_ns - round(f.delay_ms * 1e6)
            older = [(t, im) for t, im in hist.frames if t <= target]
            if not older:
                return None
            t_old, im_old = older[-1]
            return [Image(cam, ENC_RGB8, im_old.data, capture_time_ns=t_old)]
        if f.kind == "desync":
            skew = round(f.skew_ms * 1e6)
            return [Image(i.camera_id, i.encoding, i.data, capture_time_ns=t_ns + skew) for i in imgs]
        return imgs

    def due_process_faults(self, t_ns: int) -> list[ActiveFault]:
        """Process faults whose onset has come (each returned once)."""
        due = [f for f in self.process_faults if f.start_ns <= t_ns]
        self.process_faults = [f for f in self.process_faults if f.start_ns > t_ns]
        return due
