"""What the stack saw: the recorded cameras and the stack's view, for the report.

- *Strips* (PNG): at each collision and at the moment of least clearance, up to
  ``STRIP_FRAMES`` captures evenly spread over the ``STRIP_SECONDS`` before it, each a column
  of the left and right camera, the stack's refined depth of each and its superpixel weights
  (the ``/stack/view/*`` topics; a flight without them shows the cameras only), titled with
  the time before the event, p_coll and the heading the stack chose (ψ_t).
- *Scrubber frames* (JPEG, ``frames/NNNNNN.jpg``): one small tile per capture (at most
  ``MAX_SCRUB_FRAMES``, evenly strided): cameras on top, refined depth, then weights, left
  and right; the page steps through them with plain JavaScript.

Depth is drawn with a fixed scale (``DEPTH_RANGE_M``, near is bright) and weights with a
fixed one (``WEIGHT_RANGE``), so tiles of one flight compare directly.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from hil.record import topics as tp
from hil.record.record import FlightRecord, iter_bag_messages

STRIP_SECONDS = 3.0
STRIP_FRAMES = 6
MAX_SCRUB_FRAMES = 400
TILE_W, TILE_H = 128, 96
DEPTH_RANGE_M = 15.0
WEIGHT_RANGE = 1.0

_CAM_TOPICS = {tp.IMAGE_TOPICS[(cam, "rgb")]: (tp.CAMERA_IDS[cam], "rgb") for cam in ("left", "right")}
_VIEW_TOPICS = {t: (tp.CAMERA_IDS[cam], kind) for (cam, kind), t in tp.VIEW_TOPICS.items()}


@dataclass
class Capture:
    """The images of one capture time: camera RGB and the stack's view, by camera id."""

    t_ns: int
    rgb: dict[int, NDArray[Any]] = field(default_factory=dict)
    depth: dict[int, NDArray[Any]] = field(default_factory=dict)
    weights: dict[int, NDArray[Any]] = field(default_factory=dict)


@dataclass(frozen=True)
class Moment:
    """An instant the report looks back from: a collision or the least clearance."""

    key: str  # file-name stem, e.g. "collision_1"
    title: str
    t_ns: int


def moments(record: FlightRecord) -> list[Moment]:
    """Each collision, and the least clearance (when it is not a collision's instant)."""
    out = [Moment(f"collision_{i}", f"collision {i} with {c.other} at {c.t_ns / 1e9:.2f} s", c.t_ns)
           for i, c in enumerate(record.collisions, 1)]
    c = record.min_clearance_m
    if len(c) and np.isfinite(c).any():
        i = int(np.nanargmin(c))
        t = int(record.t_ns[i])
        if not any(abs(m.t_ns - t) < 100_000_000 for m in out):
            out.append(Moment("least_clearance", f"least clearance {float(c[i]):.2f} m at {t / 1e9:.2f} s", t))
    return out


def strip_times(capture_ns: Sequence[int], t_event_ns: int) -> list[int]:
    """Up to STRIP_FRAMES capture times evenly over the STRIP_SECONDS up to the event (the last
    capture at or before it included)."""
    lo = t_event_ns - int(STRIP_SECONDS * 1e9)
    win = [int(t) for t in capture_ns if lo <= int(t) <= t_event_ns]
    if len(win) <= STRIP_FRAMES:
        return win
    idx = np.linspace(0, len(win) - 1, STRIP_FRAMES).round().astype(int)
    return [win[i] for i in sorted(set(idx.tolist()))]


def scrub_times(capture_ns: Sequence[int]) -> list[int]:
    """The captures the scrubber shows: all, or MAX_SCRUB_FRAMES evenly strided."""
    caps = [int(t) for t in capture_ns]
    if len(caps) <= MAX_SCRUB_FRAMES:
        return caps
    idx = np.linspace(0, len(caps) - 1, MAX_SCRUB_FRAMES).round().astype(int)
    return [caps[i] for i in sorted(set(idx.tolist()))]


def iter_captures(bag: Path, wanted: set[int]) -> Iterator[Capture]:
    """The captures at the ``wanted`` times, in time order, read from the bag in one pass."""
    topics = set(_CAM_TOPICS) | set(_VIEW_TOPICS)
    pending: dict[int, Capture] = {}
    for topic, t, msg in iter_bag_messages(bag, topics):
        stamp = tp.stamp_ns(msg.header)
        for old in sorted(k for k in pending if k < t - 1_000_000_000):
            yield pending.pop(old)  # everything of a capture is logged at its capture time
        if stamp not in wanted:
            continue
        cap = pending.setdefault(stamp, Capture(stamp))
        if topic in _CAM_TOPICS:
            cap.rgb[_CAM_TOPICS[topic][0]] = tp.decode_image(msg)
        else:
            cam, kind = _VIEW_TOPICS[topic]
            (cap.depth if kind == "depth" else cap.weights)[cam] = tp.decode_image(msg)
    for k in sorted(pending):
        yield pending.pop(k)


def _colour(a: NDArray[Any] | None, scale: float, near_bright: bool) -> NDArray[np.uint8]:
    """A float image as RGB uint8 through the turbo colormap on a fixed scale; grey if absent."""
    if a is None:
        return np.full((TILE_H, TILE_W, 3), 200, dtype=np.uint8)
    x = np.nan_to_num(np.asarray(a, dtype=np.float32), nan=scale, posinf=scale, neginf=0.0)
    x = np.clip(x / scale, 0.0, 1.0)
    if near_bright:
        x = 1.0 - x
    bgr = cv2.applyColorMap((x * 255).astype(np.uint8), cv2.COLORMAP_TURBO)
    return np.ascontiguousarray(bgr[:, :, ::-1])


def _fit(a: NDArray[np.uint8]) -> NDArray[np.uint8]:
    return np.asarray(cv2.resize(a, (TILE_W, TILE_H), interpolation=cv2.INTER_AREA if a.shape[1] > TILE_W
                                 else cv2.INTER_NEAREST), dtype=np.uint8)


def tile(cap: Capture) -> NDArray[np.uint8]:
    """One scrubber tile (RGB): rows camera, refined depth, weights; columns left, right."""
    rows = []
    for kind in ("rgb", "depth", "weights"):
        cols = []
        for cam in (0, 1):
            if kind == "rgb":
                a = cap.rgb.get(cam)
                img = np.full((TILE_H, TILE_W, 3), 200, dtype=np.uint8) if a is None else _fit(np.asarray(a))
            elif kind == "depth":
                img = _fit(_colour(cap.depth.get(cam), DEPTH_RANGE_M, True))
            else:
                img = _fit(_colour(cap.weights.get(cam), WEIGHT_RANGE, False))
            cols.append(img)
        rows.append(np.concatenate(cols, axis=1))
    return np.concatenate(rows, axis=0)


def write_scrub_frames(caps: Sequence[Capture], folder: Path) -> list[str]:
    """JPEG tiles into ``folder``; their file names relative to the report folder, in order."""
    folder.mkdir(parents=True, exist_ok=True)
    names = []
    for i, cap in enumerate(caps):
        p = folder / f"{i:06d}.jpg"
        cv2.imwrite(str(p), tile(cap)[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, 80])
        names.append(f"{folder.name}/{p.name}")
    return names


def _nearest(series: Any, t_ns: int) -> float | None:
    """The stack's value for the frame captured at ``t_ns`` (values carry their frame's capture
    time, to the millisecond); None when the stack sent none for that frame."""
    if series is None or not len(series.t_ns):
        return None
    i = int(np.argmin(np.abs(series.t_ns - t_ns)))
    if abs(int(series.t_ns[i]) - t_ns) >= 1_000_000:
        return None
    v = float(series.value[i])
    return v if math.isfinite(v) else None


def plot_strip(record: FlightRecord, moment: Moment, caps: Sequence[Capture], path: Path) -> Path:
    """The strip of one moment (see the module docstring)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    rows = [("left camera", "rgb", 0), ("right camera", "rgb", 1), ("left refined depth", "depth", 0),
            ("right refined depth", "depth", 1), ("left weights", "weights", 0), ("right weights", "weights", 1)]
    n = max(1, len(caps))
    fig = Figure(figsize=(1.9 * n + 1.4, 1.45 * len(rows) + 0.8), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(rows), n, squeeze=False)
    for j in range(n):
        cap = caps[j] if caps else None
        for i, (label, kind, cam) in enumerate(rows):
            ax = axes[i][j]
            ax.set_xticks([])
            ax.set_yticks([])
            if j == 0:
                ax.set_ylabel(label, fontsize=8)
            if cap is None:
                ax.text(0.5, 0.5, "no frames recorded", ha="center", va="center", transform=ax.transAxes)
                continue
            src = getattr(cap, kind).get(cam)
            if src is None:
                ax.text(0.5, 0.5, "not recorded", ha="center", va="center", fontsize=7, color="#57606a",
                        transform=ax.transAxes)
                continue
            if kind == "rgb":
                ax.imshow(np.asarray(src))
            elif kind == "depth":
                ax.imshow(np.asarray(src), cmap="turbo_r", vmin=0.0, vmax=DEPTH_RANGE_M, interpolation="nearest")
            else:
                ax.imshow(np.asarray(src), cmap="turbo", vmin=0.0, vmax=WEIGHT_RANGE, interpolation="nearest")
        if cap is not None:
            dt = (cap.t_ns - moment.t_ns) / 1e9
            p = _nearest(record.values.get("p_coll"), cap.t_ns)
            psi = _nearest(record.values.get("psi_t"), cap.t_ns)
            extra = "" if p is None else f"\np_coll {p:.2f}"
            extra += "" if psi is None else f", ψ_t {math.degrees(psi):.0f}°"
            axes[0][j].set_title(f"{dt:+.1f} s{extra}", fontsize=8)
    fig.suptitle(f"What the stack saw before the {moment.title}", fontsize=10)
    fig.savefig(path, dpi=90)
    return path


@dataclass(frozen=True)
class SeenFiles:
    """What :func:`write_seen` wrote (paths relative to the report folder)."""

    strips: list[tuple[Moment, str]]
    scrub: list[dict[str, Any]]  # per tile: src, t (s), p_coll, v_d, psi_t (deg), x, y (ENU m)
    view_recorded: bool


def write_seen(record: FlightRecord, bag: Path, out: Path) -> SeenFiles:
    """The strips and the scrubber tiles of a flight whose bag has camera images, into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    caps_ns = [int(t) for t in record.frames.capture_ns]
    marks = moments(record)
    strip_want = {m.key: strip_times(caps_ns, m.t_ns) for m in marks}
    scrub_want = scrub_times(caps_ns)
    wanted = set(scrub_want).union(*strip_want.values()) if strip_want else set(scrub_want)
    got = {c.t_ns: c for c in iter_captures(bag, wanted) if c.rgb}
    if not got:  # the flight recorded no camera images (``--no-images``)
        return SeenFiles([], [], False)
    strips = []
    for m in marks:
        caps = [got[t] for t in strip_want[m.key] if t in got]
        p = out / f"strip_{m.key}.png"
        plot_strip(record, m, caps, p)
        strips.append((m, p.name))
    shown = [got[t] for t in scrub_want if t in got]
    names = write_scrub_frames(shown, out / "frames")
    p_truth, t_truth = record.truth_position_enu, record.t_ns
    scrub = []
    for cap, name in zip(shown, names, strict=True):
        x = y = None
        if len(t_truth):
            x = float(np.interp(cap.t_ns, t_truth, p_truth[:, 0]))
            y = float(np.interp(cap.t_ns, t_truth, p_truth[:, 1]))
        psi = _nearest(record.values.get("psi_t"), cap.t_ns)
        scrub.append({
            "src": name, "t": cap.t_ns / 1e9, "p_coll": _nearest(record.values.get("p_coll"), cap.t_ns),
            "v_d": _nearest(record.values.get("v_d"), cap.t_ns),
            "psi_t": None if psi is None else math.degrees(psi), "x": x, "y": y,
        })
    return SeenFiles(strips, scrub, any(c.depth for c in got.values()))
