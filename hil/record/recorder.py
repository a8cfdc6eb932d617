"""The streaming flight recorder: a rosbag2 (MCAP) plus an append-only JSONL sidecar.

Crash safety (a flight that ends badly still leaves a readable record up to its last moment):

- ``flight.jsonl``: every non-image sample is one JSON line, written line-buffered, so it is in
  the OS page cache (and survives a SIGKILL of the harness) as soon as the call returns.
  ``load_record`` falls back to it when the bag was never closed. Floats keep their exact repr.
- the bag: rosbags' MCAP writer buffers a chunk in memory until it reaches 1 MiB; we close the
  chunk and flush the file at least every ``flush_interval_ns`` of sim time (default 1 s), so a
  torn bag keeps all images but the last second. :func:`hil.record.salvage.recover_bag`
  rewrites a torn bag into a complete one. ``metadata.yaml`` is written at :meth:`close`.

The chunk flush reaches into rosbags' storage writer (``Writer.storage``, ``McapWriter.close_chunk``
and ``.bio``, public names of rosbags 0.11); the killed-writer test pins that behaviour.
"""

from __future__ import annotations

import json
import threading
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import numpy as np
from rosbags.interfaces import Connection
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.rosbag2.errors import WriterError
from rosbags.rosbag2.storage_mcap import McapWriter

from hil.record import topics as tp
from hil.record.errors import RecordError
from hil.record.record import (
    BAG_DIR,
    SIDECAR,
    SIDECAR_FORMAT,
    FlightRecord,
    RecordBuilder,
    slot_name,
)

_FIXED_TOPICS = (
    (tp.TOPIC_ODOM_TRUTH, tp.T_ODOM),
    (tp.TOPIC_ODOM_EST, tp.T_ODOM),
    (tp.TOPIC_CLEARANCE, tp.T_FLOAT),
    (tp.TOPIC_FRAME_SET, tp.T_STRING),
    (tp.TOPIC_SETPOINT, tp.T_TWIST),
    (tp.TOPIC_SETPOINT_MAV, tp.T_STRING),
    (tp.TOPIC_EVENTS, tp.T_STRING),
    (tp.TOPIC_COLLISIONS, tp.T_STRING),
    (tp.TOPIC_SUMMARY, tp.T_STRING),
    (tp.TOPIC_TF_STATIC, tp.T_TF),
)


class FlightRecorder:
    """Writes one flight to ``out_dir/bag`` (rosbag2, MCAP) and ``out_dir/flight.jsonl``.

    All times are integer sim nanoseconds. Thread-safe (one lock). Use as a context manager or
    call :meth:`close`; leaving a ``with`` block by an exception closes the record with
    ``{"aborted": "<exception>"}`` as its summary.
    """

    def __init__(
        self,
        out_dir: Path,
        *,
        images: bool = True,
        depth: bool = False,
        compress: bool = True,
        flush_interval_ns: int = 1_000_000_000,
        estimate_origin_enu: Any = None,
    ) -> None:
        self.out_dir = Path(out_dir)
        self.bag_dir = self.out_dir / BAG_DIR
        self.sidecar_path = self.out_dir / SIDECAR
        self.images = images
        self.depth = depth
        self.flush_interval_ns = tp.check_time_ns(flush_interval_ns, "flush_interval_ns")
        if self.bag_dir.exists() or self.sidecar_path.exists():
            raise RecordError(f"{self.out_dir} already holds a flight record ({BAG_DIR}/ or {SIDECAR})")
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()
        self._builder = RecordBuilder()
        self._writer = Writer(self.bag_dir, version=9, storage_plugin=StoragePlugin.MCAP)
        if compress:
            self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        try:
            self._writer.open()
        except WriterError as err:
            raise RecordError(f"cannot create bag {self.bag_dir}: {err}") from err
        self._conns: dict[str, Connection] = {}
        for topic, msgtype in _FIXED_TOPICS:
            self._connect(topic, msgtype)
        for (_cam, kind), topic in tp.IMAGE_TOPICS.items():
            if (kind == "rgb" and images) or (kind == "depth" and depth):
                self._connect(topic, tp.T_IMAGE)
        self._side: IO[str] | None = self.sidecar_path.open("x", encoding="utf-8", buffering=1)
        self._last_flush_ns = 0
        self._max_t_ns = 0
        self._closed_record: FlightRecord | None = None
        self._row({"k": "open", "format": SIDECAR_FORMAT, "images": images, "depth": depth})
        if estimate_origin_enu is not None:
            self.set_estimate_origin(estimate_origin_enu)

    # ------------------------------------------------------------------ plumbing

    def _connect(self, topic: str, msgtype: str) -> Connection:
        conn = self._writer.add_connection(topic, msgtype, typestore=tp.TYPESTORE)
        self._conns[topic] = conn
        return conn

    def _check_open(self) -> None:
        if self._side is None:
            raise RecordError(f"the recorder of {self.out_dir} is closed")

    def _row(self, row: dict[str, Any]) -> None:
        assert self._side is not None
        self._side.write(json.dumps(row, separators=(",", ":")) + "\n")
        self._builder.add(row)

    def _write(self, topic: str, t_ns: int, msg: Any, msgtype: str) -> None:
        conn = self._conns.get(topic) or self._connect(topic, msgtype)
        self._writer.write(conn, t_ns, tp.TYPESTORE.serialize_cdr(msg, msgtype))
        self._max_t_ns = max(self._max_t_ns, t_ns)

    def _maybe_flush(self) -> None:
        if self._max_t_ns - self._last_flush_ns >= self.flush_interval_ns:
            self._flush_bag()

    def _flush_bag(self) -> None:
        storage = self._writer.storage
        if isinstance(storage, McapWriter):
            if storage.chunk.bio.tell():
                storage.close_chunk()
            storage.bio.flush()
        self._last_flush_ns = self._max_t_ns

    def flush(self) -> None:
        """Close the pending MCAP chunk and flush both files now."""
        with self._lock:
            self._check_open()
            self._flush_bag()
            assert self._side is not None
            self._side.flush()

    # ------------------------------------------------------------------ samples

    def set_estimate_origin(self, origin_enu: Any, t_ns: int = 0) -> None:
        """Where the autopilot's local NED origin is in the world (ENU m), for the report and
        ``/tf_static`` (map -> odom). The last call wins."""
        t = tp.check_time_ns(t_ns, "set_estimate_origin t_ns")
        o = tp.vec(origin_enu, 3, "estimate origin_enu")
        with self._lock:
            self._check_open()
            self._row({"k": "origin", "t": t, "p": o.tolist()})
            self._write(tp.TOPIC_TF_STATIC, t, tp.origin_tf(t, o), tp.T_TF)

    def add_state(
        self,
        t_ns: int,
        *,
        truth_position_enu: Any,
        truth_velocity_enu: Any,
        truth_quat_xyzw: Any,
        est_position_ned: Any,
        est_velocity_ned: Any,
        est_yaw_ned_rad: float,
        min_clearance_m: float,
    ) -> None:
        """Vehicle truth (ENU, body FLU->ENU quat) and the autopilot's estimate (NED)."""
        t = tp.check_time_ns(t_ns, "add_state t_ns")
        p = tp.vec(truth_position_enu, 3, "truth_position_enu")
        v = tp.vec(truth_velocity_enu, 3, "truth_velocity_enu")
        q = tp.vec(truth_quat_xyzw, 4, "truth_quat_xyzw")
        ep = tp.vec(est_position_ned, 3, "est_position_ned")
        ev = tp.vec(est_velocity_ned, 3, "est_velocity_ned")
        ey, c = float(est_yaw_ned_rad), float(min_clearance_m)
        if not np.isfinite(q).all() or float(np.linalg.norm(q)) == 0.0:
            raise RecordError(f"truth_quat_xyzw must be a finite non-zero quaternion, got {q}")
        with self._lock:
            self._check_open()
            self._row({"k": "state", "t": t, "tp": p.tolist(), "tv": v.tolist(), "tq": q.tolist(),
                       "ep": ep.tolist(), "ev": ev.tolist(), "ey": ey, "c": c})
            self._write(tp.TOPIC_ODOM_TRUTH, t, tp.truth_odometry(t, p, v, q), tp.T_ODOM)
            self._write(tp.TOPIC_ODOM_EST, t, tp.estimate_odometry(t, ep, ev, ey), tp.T_ODOM)
            self._write(tp.TOPIC_CLEARANCE, t, tp.float_msg(c), tp.T_FLOAT)
            self._maybe_flush()

    def add_images(
        self,
        t_ns: int,
        seq: int,
        *,
        left_rgb: Any = None,
        right_rgb: Any = None,
        left_depth: Any = None,
        right_depth: Any = None,
    ) -> None:
        """One capture (frame set ``seq`` at capture time ``t_ns``); None = not sent (dropped)."""
        t = tp.check_time_ns(t_ns, "add_images t_ns")
        seq = tp.check_time_ns(seq, "add_images seq", unit="frame sets")
        given = {("left", "rgb"): left_rgb, ("right", "rgb"): right_rgb,
                 ("left", "depth"): left_depth, ("right", "depth"): right_depth}
        msgs = []
        for (cam, kind), img in given.items():
            if img is None or (kind == "rgb" and not self.images) or (kind == "depth" and not self.depth):
                continue
            frame_id = f"camera_{cam}_optical"
            what = f"{cam}_{kind}"
            build = tp.rgb_image if kind == "rgb" else tp.depth_image
            msgs.append((tp.IMAGE_TOPICS[(cam, kind)], build(t, frame_id, img, what)))
        present = [slot_name(cam, kind) for (cam, kind), img in given.items() if img is not None]
        with self._lock:
            self._check_open()
            for topic, msg in msgs:
                self._write(topic, t, msg, tp.T_IMAGE)
            payload = {"seq": seq, "capture_ns": t, "images": present}
            self._write(tp.TOPIC_FRAME_SET, t, tp.string_msg(payload), tp.T_STRING)
            self._row({"k": "frames", "t": t, "seq": seq, "images": present})
            self._maybe_flush()

    def add_command(
        self,
        t_applied_ns: int,
        capture_ns: int,
        *,
        vx: float,
        vy: float,
        vz: float,
        yaw_rad: float,
        yaw_rate_radps: float,
        type_mask: int,
        frame: int,
    ) -> None:
        """A setpoint of the stack (SET_POSITION_TARGET_LOCAL_NED fields, NED) and when it applied."""
        ta = tp.check_time_ns(t_applied_ns, "add_command t_applied_ns")
        cap = tp.check_time_ns(capture_ns, "add_command capture_ns")
        v = [float(vx), float(vy), float(vz)]
        yaw, yr = float(yaw_rad), float(yaw_rate_radps)
        with self._lock:
            self._check_open()
            self._row({"k": "cmd", "t": ta, "cap": cap, "v": v, "yaw": yaw, "yawrate": yr,
                       "mask": int(type_mask), "frame": int(frame)})
            self._write(tp.TOPIC_SETPOINT, ta, tp.setpoint_twist(cap, np.array(v), yr), tp.T_TWIST)
            payload = {"t_applied_ns": ta, "capture_ns": cap, "velocity_ned": v, "yaw_rad": yaw,
                       "yaw_rate_radps": yr, "type_mask": int(type_mask), "frame": int(frame)}
            self._write(tp.TOPIC_SETPOINT_MAV, ta, tp.string_msg(payload), tp.T_STRING)
            self._maybe_flush()

    def add_stack_value(self, t_ns: int, name: str, value: float) -> None:
        """A NAMED_VALUE_FLOAT of the stack (``p_coll``, ``v_d``, ``psi_t``, ``lat_ms``, ...)."""
        t = tp.check_time_ns(t_ns, "add_stack_value t_ns")
        topic = tp.value_topic(name)
        with self._lock:
            self._check_open()
            self._row({"k": "value", "t": t, "name": name, "value": float(value)})
            self._write(topic, t, tp.float_msg(value), tp.T_FLOAT)
            self._maybe_flush()

    def add_stack_view(self, t_ns: int, camera_id: int, kind: int, image: Any) -> None:
        """One image of the stack's view of the frame captured at ``t_ns``: camera 0/1,
        kind 0 refined depth (m) or 1 superpixel weights, H×W float."""
        t = tp.check_time_ns(t_ns, "add_stack_view t_ns")
        cam = tp.CAMERA_NAMES.get(int(camera_id))
        leaf = tp.VIEW_KINDS.get(int(kind))
        if cam is None or leaf is None:
            raise RecordError(f"stack view: camera {camera_id} (0 or 1), kind {kind} (0 depth, 1 weights)")
        msg = tp.depth_image(t, f"camera_{cam}_optical", image, f"stack view {cam} {leaf}")
        with self._lock:
            self._check_open()
            self._write(tp.VIEW_TOPICS[(cam, leaf)], t, msg, tp.T_IMAGE)
            self._maybe_flush()

    def add_view(self, view: Any) -> None:
        """:meth:`add_stack_view` of a ``hil.frames_server.View`` (the frame server's ``on_view``)."""
        self.add_stack_view(int(view.capture_time_ns), view.camera_id, view.kind, view.data)

    def add_event(self, t_ns: int, kind: str, text: str) -> None:
        """A discrete event: mode change, failsafe, injected fault, stack exit, ..."""
        t = tp.check_time_ns(t_ns, "add_event t_ns")
        with self._lock:
            self._check_open()
            self._row({"k": "event", "t": t, "kind": str(kind), "text": str(text)})
            payload = {"t_ns": t, "kind": str(kind), "text": str(text)}
            self._write(tp.TOPIC_EVENTS, t, tp.string_msg(payload), tp.T_STRING)
            self._maybe_flush()

    def add_collision(self, t_ns: int, position_enu: Any, other: str) -> None:
        """A contact of the vehicle with ``other`` (an obstacle name, ``ground``, ...)."""
        t = tp.check_time_ns(t_ns, "add_collision t_ns")
        p = tp.vec(position_enu, 3, "position_enu").tolist()
        with self._lock:
            self._check_open()
            self._row({"k": "collision", "t": t, "p": p, "other": str(other)})
            payload = {"t_ns": t, "position_enu": p, "other": str(other)}
            self._write(tp.TOPIC_COLLISIONS, t, tp.string_msg(payload), tp.T_STRING)
            self._maybe_flush()

    # ------------------------------------------------------------------ end

    def close(self, summary: dict[str, Any] | None = None) -> FlightRecord:
        """Finish the bag (index, metadata.yaml) and the sidecar; returns the record.

        Calling it again returns the same record.
        """
        with self._lock:
            if self._side is None:
                assert self._closed_record is not None
                return self._closed_record
            summ = dict(summary or {})
            # NaN/inf become null (strict JSON for Foxglove); unknown objects become their str().
            text = json.dumps(tp.json_safe(summ), allow_nan=False, default=str)
            self._write(tp.TOPIC_SUMMARY, self._max_t_ns, tp.string_msg(json.loads(text)), tp.T_STRING)
            self._writer.set_custom_data("hil_summary", text)
            self._writer.close()
            self._row({"k": "summary", "summary": json.loads(text)})
            self._row({"k": "close"})
            self._side.close()
            self._side = None
            self._closed_record = self._builder.build(source="recorder", complete=True)
            return self._closed_record

    def __enter__(self) -> FlightRecorder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._side is not None:
            self.close(None if exc is None else {"aborted": f"{exc_type.__name__ if exc_type else ''}: {exc}"})
