"""A flight record as numpy arrays, and reading it back from a report folder or a bag.

Layout of a recorded flight (written by :class:`hil.record.recorder.FlightRecorder`)::

    OUT/bag/metadata.yaml      rosbag2 metadata (written at close)
    OUT/bag/bag.mcap           the MCAP file (chunks flushed at least every sim second)
    OUT/flight.jsonl           append-only sidecar: every non-image sample, one JSON per line

:func:`load_record` reads a finished flight from its bag, and a killed one (no metadata.yaml)
from the sidecar, which is complete up to the last sample written; without a sidecar it
salvages the torn MCAP. Topics and frames are described in :mod:`hil.record.topics`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rosbags.highlevel import AnyReader
from rosbags.rosbag2.errors import ReaderError

from hil.record import topics as tp
from hil.record.errors import RecordError
from hil.record.salvage import RawMessage, find_mcap, recover_bag, salvage_messages

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

BAG_DIR = "bag"
SIDECAR = "flight.jsonl"
SIDECAR_FORMAT = 1


@dataclass(frozen=True)
class Event:
    t_ns: int
    kind: str
    text: str


@dataclass(frozen=True)
class Collision:
    t_ns: int
    position_enu: tuple[float, float, float]
    other: str


@dataclass(eq=False)
class ValueSeries:
    """One named stack value over time (NAMED_VALUE_FLOAT), stamped with frame capture times."""

    t_ns: IntArray
    value: FloatArray


@dataclass(eq=False)
class CommandTrack:
    """The stack's setpoints as applied by the harness (MAVLink NED fields)."""

    t_applied_ns: IntArray
    capture_ns: IntArray
    velocity_ned: FloatArray  # M×3, m/s (NaN where the type_mask ignores it)
    yaw_rad: FloatArray
    yaw_rate_radps: FloatArray
    type_mask: IntArray
    frame: IntArray

    def __len__(self) -> int:
        return len(self.t_applied_ns)


@dataclass(eq=False)
class FrameSets:
    """One entry per capture sent to the stack; ``images`` names the slots present."""

    seq: IntArray
    capture_ns: IntArray
    images: list[tuple[str, ...]]  # e.g. ("left_rgb", "right_rgb"); a dropped camera is absent

    def __len__(self) -> int:
        return len(self.seq)


@dataclass(eq=False)
class FlightRecord:
    """Everything a flight recorded except the pixels, as arrays in sim-time nanoseconds."""

    t_ns: IntArray
    truth_position_enu: FloatArray  # N×3 m
    truth_velocity_enu: FloatArray  # N×3 m/s
    truth_quat_xyzw: FloatArray  # N×4, body FLU -> ENU
    est_position_ned: FloatArray  # N×3 m
    est_velocity_ned: FloatArray  # N×3 m/s
    est_yaw_ned_rad: FloatArray  # N
    min_clearance_m: FloatArray  # N
    commands: CommandTrack
    values: dict[str, ValueSeries]
    events: list[Event]
    collisions: list[Collision]
    frames: FrameSets
    summary: dict[str, Any] = field(default_factory=dict)
    est_origin_enu: FloatArray | None = None  # world ENU of the estimate's local NED origin
    complete: bool = True  # False: the recorder never closed (flight killed)
    source: str = "recorder"  # recorder | bag | jsonl | salvaged-bag

    @property
    def image_counts(self) -> dict[str, int]:
        """How many images of each slot (``left_rgb``, ``right_depth``, ...) were captured."""
        counts: dict[str, int] = {}
        for imgs in self.frames.images:
            for s in imgs:
                counts[s] = counts.get(s, 0) + 1
        return counts

    @property
    def duration_ns(self) -> int:
        return int(self.t_ns[-1] - self.t_ns[0]) if len(self.t_ns) else 0

    def est_position_enu(self, origin_enu: Any = None) -> FloatArray:
        """The estimated positions in the world frame (ENU m): origin + NED -> ENU.

        ``origin_enu`` overrides the recorded origin; without either the origin is taken as
        the world origin.
        """
        o = self.est_origin_enu if origin_enu is None else np.asarray(origin_enu, dtype=float)
        e = self.est_position_ned
        enu = np.stack([e[:, 1], e[:, 0], -e[:, 2]], axis=1) if len(e) else np.zeros((0, 3))
        o3 = np.zeros(3)
        if o is not None:
            a = np.asarray(o, dtype=float).reshape(-1)[:3]
            o3[: len(a)] = a
        return enu + o3

    def value(self, name: str) -> ValueSeries:
        """The named stack value (empty arrays when the stack never sent it)."""
        return self.values.get(
            name, ValueSeries(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.float64))
        )


def slot_name(cam: str, kind: str) -> str:
    return f"{cam}_{kind}"


class RecordBuilder:
    """Builds a :class:`FlightRecord` from sidecar-format rows (dicts with key ``k``)."""

    def __init__(self) -> None:
        self.states: list[dict[str, Any]] = []
        self.cmds: list[dict[str, Any]] = []
        self.values: dict[str, list[tuple[int, float]]] = {}
        self.events: list[Event] = []
        self.collisions: list[Collision] = []
        self.frames: list[tuple[int, int, tuple[str, ...]]] = []
        self.summary: dict[str, Any] = {}
        self.origin: list[float] | None = None
        self.closed = False

    def add(self, row: dict[str, Any]) -> None:
        k = row.get("k")
        if k == "state":
            self.states.append(row)
        elif k == "cmd":
            self.cmds.append(row)
        elif k == "value":
            self.values.setdefault(row["name"], []).append((int(row["t"]), float(row["value"])))
        elif k == "event":
            self.events.append(Event(int(row["t"]), str(row["kind"]), str(row["text"])))
        elif k == "collision":
            p = row["p"]
            self.collisions.append(
                Collision(int(row["t"]), (float(p[0]), float(p[1]), float(p[2])), str(row["other"]))
            )
        elif k == "frames":
            self.frames.append((int(row["seq"]), int(row["t"]), tuple(row["images"])))
        elif k == "origin":
            self.origin = [float(x) for x in row["p"]]
        elif k == "summary":
            self.summary = dict(row["summary"] or {})
        elif k == "close":
            self.closed = True
        elif k == "open":
            if row.get("format") != SIDECAR_FORMAT:
                raise RecordError(f"sidecar format {row.get('format')!r} is not {SIDECAR_FORMAT}")
        else:
            raise RecordError(f"unknown sidecar row kind {k!r}")

    def build(self, *, source: str, complete: bool | None = None) -> FlightRecord:
        st = sorted(self.states, key=lambda r: int(r["t"]))

        def arr(key: str, n: int) -> FloatArray:
            if not st:
                return np.zeros((0, n) if n > 1 else (0,), dtype=np.float64)
            return np.array([[_f(x) for x in r[key]] if n > 1 else _f(r[key]) for r in st])

        cm = sorted(self.cmds, key=lambda r: (int(r["t"]), int(r["cap"])))
        fr = sorted(self.frames, key=lambda f: (f[1], f[0]))
        return FlightRecord(
            t_ns=np.array([int(r["t"]) for r in st], dtype=np.int64),
            truth_position_enu=arr("tp", 3),
            truth_velocity_enu=arr("tv", 3),
            truth_quat_xyzw=arr("tq", 4),
            est_position_ned=arr("ep", 3),
            est_velocity_ned=arr("ev", 3),
            est_yaw_ned_rad=arr("ey", 1),
            min_clearance_m=arr("c", 1),
            commands=CommandTrack(
                t_applied_ns=np.array([int(r["t"]) for r in cm], dtype=np.int64),
                capture_ns=np.array([int(r["cap"]) for r in cm], dtype=np.int64),
                velocity_ned=np.array([[_f(x) for x in r["v"]] for r in cm]).reshape(-1, 3),
                yaw_rad=np.array([_f(r["yaw"]) for r in cm], dtype=np.float64),
                yaw_rate_radps=np.array([_f(r["yawrate"]) for r in cm], dtype=np.float64),
                type_mask=np.array([int(r["mask"]) for r in cm], dtype=np.int64),
                frame=np.array([int(r["frame"]) for r in cm], dtype=np.int64),
            ),
            values={
                name: ValueSeries(
                    np.array([t for t, _ in s], dtype=np.int64),
                    np.array([v for _, v in s], dtype=np.float64),
                )
                for name, s in sorted(self.values.items())
                for s in [sorted(s, key=lambda tv: tv[0])]
            },
            events=sorted(self.events, key=lambda e: e.t_ns),
            collisions=sorted(self.collisions, key=lambda c: c.t_ns),
            frames=FrameSets(
                seq=np.array([f[0] for f in fr], dtype=np.int64),
                capture_ns=np.array([f[1] for f in fr], dtype=np.int64),
                images=[f[2] for f in fr],
            ),
            summary=self.summary,
            est_origin_enu=None if self.origin is None else np.array(self.origin),
            complete=self.closed if complete is None else complete,
            source=source,
        )


def _f(x: Any) -> float:
    return math.nan if x is None else float(x)


# ----------------------------------------------------------------------------- locating files


@dataclass(frozen=True)
class _Located:
    bag_dir: Path | None
    mcap: Path | None
    sidecar: Path | None

    @property
    def bag_complete(self) -> bool:
        return self.bag_dir is not None and (self.bag_dir / "metadata.yaml").exists()


def _is_bag_dir(p: Path) -> bool:
    return p.is_dir() and ((p / "metadata.yaml").exists() or any(p.glob("*.mcap")))


def _is_recorder_dir(p: Path) -> bool:
    return p.is_dir() and ((p / SIDECAR).exists() or _is_bag_dir(p / BAG_DIR))


def _locate(path: Path | str) -> _Located:
    """Find the bag and sidecar from a report folder, the recorder's folder, the bag or the .mcap.

    The recorder's folder holds ``bag/`` and ``flight.jsonl``; a report folder may be that
    folder or hold it as ``bag/`` (the runner records into ``REPORT/bag``).
    """
    p = Path(path)
    if not p.exists():
        raise RecordError(f"no flight record at {p}")
    if p.is_file() and p.suffix == ".mcap":
        side = p.parent.parent / SIDECAR
        return _Located(p.parent, p, side if side.exists() else None)
    if p.is_file() and p.name == SIDECAR:
        bag = p.parent / BAG_DIR
        return _Located(bag if _is_bag_dir(bag) else None, None, p)
    if p.is_dir():
        rec = p if _is_recorder_dir(p) else p / BAG_DIR if _is_recorder_dir(p / BAG_DIR) else None
        if rec is not None:
            bag, side = rec / BAG_DIR, rec / SIDECAR
            return _Located(bag if _is_bag_dir(bag) else None, None, side if side.exists() else None)
        if _is_bag_dir(p):
            side = p.parent / SIDECAR
            return _Located(p, None, side if side.exists() else None)
    raise RecordError(f"{p} is neither a report folder (with bag/ or {SIDECAR}), a bag, nor an .mcap")


def resolve_bag(path: Path | str, *, recover: bool = True) -> Path:
    """The complete rosbag2 directory of a flight (report folder, recorder folder, bag or .mcap),
    e.g. to hand to ``avoidance --camera bag:PATH``. A torn bag (killed flight) is first rewritten
    with :func:`recover_bag` into ``<bag>_recovered`` (reused when it exists), unless
    ``recover`` is False, which raises instead."""
    loc = _locate(path)
    if loc.bag_dir is None:
        raise RecordError(f"no bag at {path}")
    if loc.bag_complete:
        return loc.bag_dir
    done = loc.bag_dir.with_name(loc.bag_dir.name + "_recovered")
    if (done / "metadata.yaml").exists():
        return done
    if not recover:
        raise RecordError(f"bag {loc.bag_dir} was never closed (no metadata.yaml); recover_bag() it")
    return recover_bag(loc.bag_dir)


# ----------------------------------------------------------------------------- message sources


def _iter_bag(
    loc: _Located, topics: set[str] | None, *, prefix_topics: tuple[str, ...] = ()
) -> tuple[Iterator[tuple[str, int, Any]], str]:
    """(topic, bag time, decoded message) in time order, and the source name."""

    def want(topic: str) -> bool:
        return topics is None or topic in topics or topic.startswith(prefix_topics or ("\0",))

    if loc.bag_complete:
        bag_dir: Path = loc.bag_dir  # type: ignore[assignment]  # bag_complete implies it

        def gen() -> Iterator[tuple[str, int, Any]]:
            try:
                with AnyReader([bag_dir], default_typestore=tp.TYPESTORE) as reader:
                    conns = [c for c in reader.connections if want(c.topic)]
                    if not conns:  # rosbags reads every connection when given none
                        return
                    for conn, t, raw in reader.messages(connections=conns):
                        yield conn.topic, t, reader.deserialize(raw, conn.msgtype)
            except ReaderError as err:
                raise RecordError(f"cannot read bag {bag_dir}: {err}") from err

        return gen(), "bag"
    mcap = loc.mcap or (find_mcap(loc.bag_dir) if loc.bag_dir is not None else None)
    if mcap is None:
        raise RecordError("no bag to read images from")
    msgs: list[RawMessage] = [m for m in salvage_messages(mcap) if want(m.topic)]

    def gen2() -> Iterator[tuple[str, int, Any]]:
        for m in msgs:
            if m.msgtype not in tp.TYPESTORE.types:
                continue
            yield m.topic, m.t_ns, tp.TYPESTORE.deserialize_cdr(m.data, m.msgtype)

    return gen2(), "salvaged-bag"


def _value_row(topic: str, t: int, msg: Any) -> dict[str, Any]:
    return {"k": "value", "t": t, "name": topic[len(tp.TOPIC_VALUES_PREFIX) :], "value": float(msg.data)}


def _cmd_row(t: int, msg: Any) -> dict[str, Any]:
    d = json.loads(msg.data)
    return {"k": "cmd", "t": d["t_applied_ns"], "cap": d["capture_ns"],
            "v": d["velocity_ned"], "yaw": d["yaw_rad"], "yawrate": d["yaw_rate_radps"],
            "mask": d["type_mask"], "frame": d["frame"]}


def _event_row(t: int, msg: Any) -> dict[str, Any]:
    d = json.loads(msg.data)
    return {"k": "event", "t": d["t_ns"], "kind": d["kind"], "text": d["text"]}


def _collision_row(t: int, msg: Any) -> dict[str, Any]:
    d = json.loads(msg.data)
    return {"k": "collision", "t": d["t_ns"], "p": d["position_enu"], "other": d["other"]}


def _frames_row(t: int, msg: Any) -> dict[str, Any]:
    d = json.loads(msg.data)
    return {"k": "frames", "t": d["capture_ns"], "seq": d["seq"], "images": d["images"]}


def _origin_row(t: int, msg: Any) -> dict[str, Any] | None:
    o = tp.parse_origin_tf(msg)
    return None if o is None else {"k": "origin", "t": t, "p": o.tolist()}


def _summary_row(t: int, msg: Any) -> dict[str, Any]:
    return {"k": "summary", "summary": json.loads(msg.data)}


# the topics that become one sidecar row per message (the stack's values aside: a prefix)
_ROW_OF_TOPIC: dict[str, Callable[[int, Any], dict[str, Any] | None]] = {
    tp.TOPIC_SETPOINT_MAV: _cmd_row,
    tp.TOPIC_EVENTS: _event_row,
    tp.TOPIC_COLLISIONS: _collision_row,
    tp.TOPIC_FRAME_SET: _frames_row,
    tp.TOPIC_TF_STATIC: _origin_row,
    tp.TOPIC_SUMMARY: _summary_row,
}


@dataclass
class _StateJoin:
    """The three state topics of each sample (truth, estimate, clearance), keyed by stamp."""

    truth: dict[int, tuple[Any, Any, Any]] = field(default_factory=dict)
    est: dict[int, tuple[Any, Any, float]] = field(default_factory=dict)
    clear: dict[int, float] = field(default_factory=dict)

    def add(self, topic: str, t: int, msg: Any) -> bool:
        """Keep ``msg`` if it is on a state topic; False if it is not."""
        if topic == tp.TOPIC_ODOM_TRUTH:
            ts, p, v, q = tp.parse_truth(msg)
            self.truth[ts] = (p, v, q)
        elif topic == tp.TOPIC_ODOM_EST:
            ts, p, v, y = tp.parse_estimate(msg)
            self.est[ts] = (p, v, y)
        elif topic == tp.TOPIC_CLEARANCE:
            self.clear[t] = float(msg.data)
        else:
            return False
        return True

    def rows(self) -> Iterator[dict[str, Any]]:
        """One state row per sample with all three topics, in the truth topic's order."""
        for ts, (p, v, q) in self.truth.items():
            if ts not in self.est or ts not in self.clear:
                continue  # a torn tail: the three topics of one sample are written together
            ep, ev, ey = self.est[ts]
            yield {"k": "state", "t": ts, "tp": p.tolist(), "tv": v.tolist(), "tq": q.tolist(),
                   "ep": ep.tolist(), "ev": ev.tolist(), "ey": ey, "c": self.clear[ts]}


def _row_of_message(topic: str, t: int, msg: Any) -> dict[str, Any] | None:
    """The sidecar row of one message on a non-state topic; None for a topic that has none."""
    if topic.startswith(tp.TOPIC_VALUES_PREFIX):
        return _value_row(topic, t, msg)
    make = _ROW_OF_TOPIC.get(topic)
    return None if make is None else make(t, msg)


def _rows_from_bag(msgs: Iterable[tuple[str, int, Any]]) -> Iterator[dict[str, Any]]:
    """Bag messages -> sidecar-format rows (the state topics are joined on their stamps)."""
    states = _StateJoin()
    for topic, t, msg in msgs:
        if states.add(topic, t, msg):
            continue
        row = _row_of_message(topic, t, msg)
        if row is not None:
            yield row
    yield from states.rows()

_NON_IMAGE = {
    tp.TOPIC_ODOM_TRUTH, tp.TOPIC_ODOM_EST, tp.TOPIC_CLEARANCE, tp.TOPIC_SETPOINT_MAV,
    tp.TOPIC_EVENTS, tp.TOPIC_COLLISIONS, tp.TOPIC_FRAME_SET, tp.TOPIC_SUMMARY, tp.TOPIC_TF_STATIC,
}


def read_sidecar(path: Path) -> RecordBuilder:
    """Rows of a sidecar; a torn last line (the writer was killed mid-line) is ignored."""
    b = RecordBuilder()
    try:
        lines = path.read_text(encoding="utf-8").split("\n")
    except OSError as err:
        raise RecordError(f"cannot read {path}: {err}") from err
    last = len(lines) - 1
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as err:
            if i == last:
                break  # torn tail
            raise RecordError(f"{path}:{i + 1}: not JSON ({err})") from err
        b.add(row)
    return b


def load_record(path: Path | str, *, prefer: str = "auto") -> FlightRecord:
    """The record of a flight: a report folder, its ``bag/`` directory, the ``.mcap`` or the sidecar.

    ``prefer``: ``auto`` (the bag when it was closed, else the sidecar, else a salvaged bag),
    ``bag`` or ``jsonl`` to force one source.
    """
    if prefer not in ("auto", "bag", "jsonl"):
        raise RecordError(f"prefer must be auto, bag or jsonl, got {prefer!r}")
    loc = _locate(path)
    use_bag = prefer == "bag" or (prefer == "auto" and (loc.bag_complete or loc.sidecar is None))
    if not use_bag:
        if loc.sidecar is None:
            raise RecordError(f"no {SIDECAR} next to {path}")
        b = read_sidecar(loc.sidecar)
        return b.build(source="jsonl", complete=b.closed and loc.bag_complete)
    if loc.bag_dir is None and loc.mcap is None:
        raise RecordError(f"no bag at {path}")
    msgs, source = _iter_bag(loc, _NON_IMAGE, prefix_topics=(tp.TOPIC_VALUES_PREFIX,))
    b = RecordBuilder()
    for row in _rows_from_bag(msgs):
        b.add(row)
    return b.build(source=source, complete=loc.bag_complete)


# ----------------------------------------------------------------------------- replay


CameraFrames = tuple[int, int, dict[int, NDArray[Any]], dict[int, NDArray[Any]]]


def iter_camera_frames(bag_path: Path | str, *, sync_tolerance_ns: int = 0) -> Iterator[CameraFrames]:
    """(seq, capture_ns, {cam_id: rgb HxWx3 uint8}, {cam_id: depth HxW float32}) in capture order.

    Our bags name each capture on ``/camera/frame_set``; a foreign bag with only the camera
    topics gets its images grouped by header stamp (left and right within
    ``sync_tolerance_ns`` of each other join one set) and numbered 0, 1, 2, ...
    Works on a torn bag too (salvaged in memory).
    """
    loc = _locate(bag_path)
    if loc.bag_dir is None and loc.mcap is None:
        raise RecordError(f"no bag at {bag_path}")
    wanted = set(tp.IMAGE_TOPICS.values()) | {tp.TOPIC_FRAME_SET}
    msgs, _ = _iter_bag(loc, wanted)
    pending: dict[int, dict[str, NDArray[Any]]] = {}
    seqs: dict[int, int] = {}
    auto_seq = 0
    any_frame_set = False

    def emit(upto: int) -> Iterator[CameraFrames]:
        nonlocal auto_seq
        for cap in sorted(k for k in pending if k < upto):
            imgs = pending.pop(cap)
            seq = seqs.pop(cap) if cap in seqs else auto_seq
            auto_seq = seq + 1
            rgb = {tp.CAMERA_IDS[s.split("_")[0]]: a for s, a in imgs.items() if s.endswith("_rgb")}
            dep = {tp.CAMERA_IDS[s.split("_")[0]]: a for s, a in imgs.items() if s.endswith("_depth")}
            yield seq, cap, rgb, dep

    for topic, t, msg in msgs:
        if topic == tp.TOPIC_FRAME_SET:
            d = json.loads(msg.data)
            any_frame_set = True
            seqs[int(d["capture_ns"])] = int(d["seq"])
            pending.setdefault(int(d["capture_ns"]), {})
            continue
        cam, kind = tp.TOPIC_TO_SLOT[topic]
        cap = tp.stamp_ns(msg.header)
        if not any_frame_set and sync_tolerance_ns > 0:
            near = [k for k in pending if abs(k - cap) <= sync_tolerance_ns
                    and slot_name(cam, kind) not in pending[k]]
            if near:
                cap = min(near, key=lambda k: abs(k - cap))
        pending.setdefault(cap, {})[slot_name(cam, kind)] = tp.decode_image(msg)
        yield from emit(t - sync_tolerance_ns)
    yield from emit(2**63 - 1)


def iter_bag_messages(path: Path | str, topics: set[str]) -> Iterator[tuple[str, int, Any]]:
    """(topic, bag time, decoded message) of ``topics`` in time order, from a report folder,
    bag or .mcap; a torn bag (killed flight) is salvaged in memory."""
    loc = _locate(path)
    if loc.bag_dir is None and loc.mcap is None:
        raise RecordError(f"no bag at {path}")
    msgs, _ = _iter_bag(loc, topics)
    return msgs


def recorded_commands(bag_path: Path | str) -> CommandTrack:
    """The setpoints a flight applied (for comparing a replay with the original flight)."""
    return load_record(bag_path).commands
