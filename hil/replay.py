"""``hil replay BAG``: the camera topics of a bag, fed to the stack open loop.

The stack runs with its normal command line. It reads the bag's frames over the same TCP
frame transport as in flight, in capture order, one frame set at a time (lockstep: the next
set goes out when the stack has acked the last one). On MAVLink it talks to a *playback
autopilot*: a small PX4-like peer that accepts arming, take-off, OFFBOARD and land, acks
them and reports them in its HEARTBEAT. Nothing is simulated: the vehicle's motion is the
recorded one whatever the stack commands (open loop).

- A harness flight's bag: the playback autopilot sends the stack what the flight's autopilot
  sent it, packet for packet from ``flight.tlog`` (every packet generated up to the frame's
  capture time goes out before the frame, as the lockstep runner releases them; its
  COMMAND_ACKs are made afresh). Without a tlog it streams the recorded state estimate instead
  (LOCAL_POSITION_NED, yaw-only ATTITUDE at the recorded 50 Hz: close, not exact). The frames
  keep their sequence numbers and capture times, the stack gets the flight's mission flags
  (``--altitude``, ``--config``, ``--baseline`` from the recorded command line), and its
  setpoints are compared with the recorded ones, frame by frame: bit-exact for the same stack,
  config and seed.
- Any other bag (a real drone's: topics named by the user, JPEG/PNG or raw images,
  sqlite3 or MCAP, see :mod:`hil.record.cameras`): no estimate was recorded, so the playback
  autopilot *hovers*: it reports HOME_POSITION at 0 m AMSL, the vehicle on the ground at the
  origin until take-off, then in the air at the take-off altitude the stack asked for, yaw 0,
  until it lands. Capture times are the header stamps, shifted so the first frame is at
  1 s (MAVLink's time_boot_ms is 32-bit milliseconds; epoch stamps do not fit). There are no
  recorded setpoints to compare with: replay.json and ``commands.png`` show the stack's
  commands over time.

Either way the replay fails when the stack answered fewer than ``min_answered`` of the frame
sets from its first answer on (before it, the stack arms and climbs and answers nothing by
design; a stack that never answers has answered 0 %): a replay in which the stack did
nothing proves nothing.
"""

from __future__ import annotations

import contextlib
import json
import math
import shlex
import socket
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from pymavlink.dialects.v20 import common as mavlink

from hil.errors import FrameTransportError, LockstepTimeout
from hil.frames_server import ENC_DEPTH32F, ENC_RGB8, FrameServer, Image
from hil.process import ManagedProcess
from hil.record import RecordError
from hil.record.cameras import CameraTopics
from hil.runner.flight import default_stack_command, free_udp_port
from hil.runner.stack_link import named_value, stack_argv, wait_for_setpoint

PX4_MAIN_AUTO = 4
PX4_MAIN_OFFBOARD = 6
PX4_SUB_LOITER = 3
PX4_SUB_TAKEOFF = 2
PX4_SUB_LAND = 6

#: Setpoints of a replay agree with the recorded ones within these.
VELOCITY_TOL_MPS = 0.25
YAW_TOL_DEG = 10.0
#: Default share of frame sets the stack must answer.
MIN_ANSWERED = 0.9
#: Left and right images of a foreign bag within this of each other form one frame set.
SYNC_TOLERANCE_NS = 20_000_000
#: A foreign bag's first frame is replayed at this capture time.
FIRST_FRAME_NS = 1_000_000_000
ON_GROUND_BELOW_M = 0.15


class _Writer:
    def __init__(self, peer: PlaybackAutopilot) -> None:
        self._peer = peer

    def write(self, buf: bytes) -> None:
        self._peer._sendto(bytes(buf))


@dataclass
class PlaybackAutopilot:
    """A PX4-like MAVLink peer that plays a recorded estimate back (or hovers, with
    ``hover=True`` and no samples) and accepts the stack's commands."""

    stack_port: int
    t_ns: Any  # recorded sample times
    pos_ned: Any
    vel_ned: Any
    yaw_ned: Any
    hover: bool = False
    #: the autopilot's own packets to the stack as the flight's tlog has them (sim ns, bytes):
    #: when given, they are sent instead of telemetry made from the record (the exact stream)
    tlog: list[tuple[int, bytes]] | None = None
    commands: list[tuple[int, Any]] = field(default_factory=list)
    values: dict[str, list[tuple[int, float]]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.mav = mavlink.MAVLink(_Writer(self), srcSystem=1, srcComponent=1)
        self.mav.robust_parsing = True
        self.armed = False
        self.main_mode, self.sub_mode = PX4_MAIN_AUTO, PX4_SUB_LOITER
        self.altitude_m = 0.0  # hover mode: height above home
        self._idx = 0
        self._last_hb_ns: int | None = None
        self._setpoint_ms: set[int] = set()

    def _sendto(self, buf: bytes) -> None:
        with contextlib.suppress(OSError):  # nobody listening yet
            self.sock.sendto(buf, ("127.0.0.1", self.stack_port))

    def _custom_mode(self) -> int:
        return (self.main_mode << 16) | (self.sub_mode << 24 if self.main_mode == PX4_MAIN_AUTO else 0)

    def stream_until(self, t_ns: int) -> None:
        """Telemetry of every recorded sample up to ``t_ns`` (hover: one sample at ``t_ns``),
        and a 1 Hz heartbeat; with a tlog, its packets generated before ``t_ns``."""
        if self.tlog is not None:
            while self._idx < len(self.tlog) and self.tlog[self._idx][0] <= t_ns:
                self._sendto(self.tlog[self._idx][1])
                self._idx += 1
            return
        if self._last_hb_ns is None or t_ns - self._last_hb_ns >= 1_000_000_000:
            self._heartbeat()
            self._last_hb_ns = t_ns
        if self.hover:
            ms = t_ns // 1_000_000
            self.mav.home_position_send(0, 0, 0, 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0)
            self._sample(ms, (0.0, 0.0, -self.altitude_m), (0.0, 0.0, 0.0), 0.0)
            return
        n = len(self.t_ns)
        while self._idx < n and int(self.t_ns[self._idx]) <= t_ns:
            i = self._idx
            self._sample(int(self.t_ns[i]) // 1_000_000, self.pos_ned[i], self.vel_ned[i], float(self.yaw_ned[i]))
            self._idx += 1

    def _sample(self, ms: int, p: Any, v: Any, yaw: float) -> None:
        self.mav.local_position_ned_send(ms, *(float(x) for x in p), *(float(x) for x in v))
        self.mav.attitude_send(ms, 0.0, 0.0, yaw, 0.0, 0.0, 0.0)
        on_ground = -float(p[2]) < ON_GROUND_BELOW_M
        landed = mavlink.MAV_LANDED_STATE_ON_GROUND if on_ground else mavlink.MAV_LANDED_STATE_IN_AIR
        self.mav.extended_sys_state_send(mavlink.MAV_VTOL_STATE_MC, landed)

    def _heartbeat(self) -> None:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        self.mav.heartbeat_send(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, base, self._custom_mode(), mavlink.MAV_STATE_ACTIVE
        )

    def service(self) -> None:
        while True:
            try:
                data = self.sock.recv(65535)
            except (BlockingIOError, InterruptedError, ConnectionRefusedError):
                return
            except OSError:
                return
            for m in self.mav.parse_buffer(data) or []:
                self._handle(m)

    def has_setpoint(self, capture_ms: int) -> bool:
        """Whether a setpoint answering the frame captured at ``capture_ms`` has arrived."""
        return capture_ms in self._setpoint_ms

    def _handle(self, m: Any) -> None:
        mtype = m.get_type()
        if mtype == "COMMAND_LONG":
            result = mavlink.MAV_RESULT_ACCEPTED
            if m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
                self.armed = m.param1 > 0.5
            elif m.command == mavlink.MAV_CMD_NAV_TAKEOFF:
                self.main_mode, self.sub_mode = PX4_MAIN_AUTO, PX4_SUB_TAKEOFF
                if self.hover:  # param7 is AMSL; home is at 0 m
                    self.altitude_m = float(m.param7) if math.isfinite(m.param7) and m.param7 > 0 else 2.5
            elif m.command == mavlink.MAV_CMD_NAV_LAND:
                self.main_mode, self.sub_mode = PX4_MAIN_AUTO, PX4_SUB_LAND
                if self.hover:
                    self.altitude_m = 0.0
                    self.armed = False
            elif m.command == mavlink.MAV_CMD_DO_SET_MODE:
                self.main_mode, self.sub_mode = int(m.param2), int(m.param3)
            else:
                result = mavlink.MAV_RESULT_UNSUPPORTED
            self.mav.command_ack_send(m.command, result)
            if self.tlog is None:  # with a tlog, the flight's own heartbeats report the modes
                self._heartbeat()
        elif mtype == "SET_POSITION_TARGET_LOCAL_NED":
            self.commands.append((int(m.time_boot_ms), m))
            self._setpoint_ms.add(int(m.time_boot_ms))
        elif mtype == "NAMED_VALUE_FLOAT":
            name, t, v = named_value(m)
            self.values.setdefault(name, []).append((t, v))

    def close(self) -> None:
        self.sock.close()


@dataclass
class _Source:
    """What a bag gives the replay: its frames, the record beside it, its calibration."""

    bag_dir: Path
    frames: list[Any]
    record: Any
    calibration: Path
    harness_bag: bool
    time_offset_ns: int  # replayed capture time = bag stamp + offset
    topics: dict[str, str]


def _is_harness_bag(bag_dir: Path) -> bool:
    from hil.record import topics as tp

    meta = bag_dir / "metadata.yaml"
    if not meta.exists():
        return True  # torn: only our recorder leaves bags without metadata
    try:
        info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
        names = {t["topic_metadata"]["name"] for t in info["topics_with_message_count"]}
    except (OSError, KeyError, TypeError, yaml.YAMLError) as err:
        raise RecordError(f"{meta}: not a rosbag2 metadata file: {err}") from err
    return tp.TOPIC_FRAME_SET in names


def _open_source(bag: Path, topics: CameraTopics | None, calibration: Path | None, out_dir: Path) -> _Source:
    from hil.record import CommandTrack, iter_camera_frames, load_record, resolve_bag
    from hil.record.cameras import CameraBag

    bag_dir = resolve_bag(bag)
    report_dir = bag_dir.parent
    if topics is None and _is_harness_bag(bag_dir):
        rec: Any = load_record(report_dir if (report_dir / "flight.jsonl").exists() else bag_dir)
        calib = calibration or (report_dir / "rig.yaml")
        if not Path(calib).exists():
            raise RecordError(f"no rig calibration next to the bag ({calib}); pass --calibration")
        frames = list(iter_camera_frames(bag_dir))
        names = {"left": "/camera/left/image_raw", "right": "/camera/right/image_raw"}
        return _Source(bag_dir, frames, rec, Path(calib), True, 0, names)
    with CameraBag(bag_dir, topics or CameraTopics()) as cams:
        frames = list(cams.frames(SYNC_TOLERANCE_NS))
        if calibration is None:
            rig = cams.calibration()
            calibration = out_dir / "rig.yaml"
            calibration.write_text(yaml.safe_dump(rig, sort_keys=False))
        names = {("left" if r.camera_id == 0 else "right") + ("" if r.kind == "rgb" else "_depth"): t
                 for t, r in cams.resolved.items()}
    if not Path(calibration).exists():
        raise RecordError(f"--calibration {calibration}: no such file")
    offset = FIRST_FRAME_NS - frames[0][1] if frames else 0
    frames = [(seq, cap + offset, rgb, dep) for seq, cap, rgb, dep in frames]
    empty = CommandTrack(*(np.zeros(0, dtype=np.int64),) * 2, np.zeros((0, 3)), np.zeros(0), np.zeros(0),
                         np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
    rec = _ForeignRecord(empty)
    return _Source(bag_dir, frames, rec, Path(calibration), False, offset, names)


@dataclass
class _ForeignRecord:
    """The part of a FlightRecord replay reads, for a bag with cameras only."""

    commands: Any
    summary: dict[str, Any] = field(default_factory=dict)
    t_ns: Any = field(default_factory=lambda: np.zeros(0, dtype=np.int64))


def _command_track(cmds: list[tuple[int, Any]]) -> Any:
    from hil.record import CommandTrack

    return CommandTrack(
        t_applied_ns=np.array([ms * 1_000_000 for ms, _ in cmds], dtype=np.int64),
        capture_ns=np.array([ms * 1_000_000 for ms, _ in cmds], dtype=np.int64),
        velocity_ned=np.array([[m.vx, m.vy, m.vz] for _ms, m in cmds], dtype=float).reshape(-1, 3),
        yaw_rad=np.array([m.yaw for _ms, m in cmds], dtype=float),
        yaw_rate_radps=np.array([m.yaw_rate for _ms, m in cmds], dtype=float),
        type_mask=np.array([m.type_mask for _ms, m in cmds], dtype=np.int64),
        frame=np.array([m.coordinate_frame for _ms, m in cmds], dtype=np.int64),
    )


#: MAVLink ids of packets the playback makes itself rather than replaying them from a tlog
_COMMAND_ACK = 77
_AUTOPILOT_COMPONENT = 1


def autopilot_packets(tlog: Path) -> list[tuple[int, bytes]]:
    """The packets the autopilot (component 1) sent, from a flight's tlog, stamped in sim ns;
    its COMMAND_ACKs are left out (the playback answers the replayed stack's commands)."""
    from hil.autopilot.tlog import read_tlog

    out = []
    for t_us, pkt in read_tlog(tlog):
        if pkt[0] == 0xFD:
            comp, msgid = pkt[6], int.from_bytes(pkt[7:10], "little")
        else:
            comp, msgid = pkt[4], pkt[5]
        if comp == _AUTOPILOT_COMPONENT and msgid != _COMMAND_ACK:
            out.append((t_us * 1000, bytes(pkt)))
    return out


def _recorded_flags(summary: dict[str, Any]) -> dict[str, str]:
    """The mission flags the flight gave the stack (--altitude, --config, --baseline), from
    the command line its summary recorded."""
    try:
        argv = shlex.split(str(summary.get("stack_command") or ""))
    except ValueError:
        return {}
    return {a: argv[i + 1] for i, a in enumerate(argv[:-1]) if a in ("--altitude", "--config", "--baseline")}


def _last_phase(log_path: Path) -> str | None:
    """The stack's last mission phase, from its log ("phase A -> B at ...")."""
    try:
        lines = log_path.read_text(errors="replace").splitlines()
    except OSError:
        return None
    for line in reversed(lines):
        if " phase " in line and " -> " in line:
            return line.split(" -> ", 1)[1].split()[0]
    return None


def _series(src: _Source, cmds: list[tuple[int, Any]], values: dict[str, list[tuple[int, float]]]) -> dict[str, Any]:
    """The stack's commands over time (s since the first frame), for replay.json and the plot."""
    t0 = src.frames[0][1] if src.frames else 0

    def ts(t_ns: int) -> float:
        return (t_ns - t0) / 1e9

    out: dict[str, Any] = {
        "t_s": [ts(ms * 1_000_000) for ms, _ in cmds],
        "vn_mps": [float(m.vx) for _, m in cmds],
        "ve_mps": [float(m.vy) for _, m in cmds],
        "vd_mps": [float(m.vz) for _, m in cmds],
        "yaw_deg": [math.degrees(float(m.yaw)) for _, m in cmds],
        "values": {name: {"t_s": [ts(t) for t, _ in s], "value": [v for _, v in s]}
                   for name, s in sorted(values.items()) if name in ("p_coll", "v_d", "psi_t", "delta_h")},
    }
    return _strict(out)


def _strict(x: Any) -> Any:
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _strict(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_strict(v) for v in x]
    return x


def plot_commands(series: dict[str, Any], path: Path) -> Path:
    """The stack's commanded speed, yaw and p_coll over the replay."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 6), layout="constrained")
    ax1, ax2, ax3 = fig.subplots(3, 1, sharex=True)
    t = np.asarray(series["t_s"], dtype=float)

    def arr(key: str) -> np.ndarray:
        return np.array([np.nan if v is None else v for v in series[key]], dtype=float)

    if t.size:
        ax1.plot(t, np.hypot(arr("vn_mps"), arr("ve_mps")), label="horizontal speed")
        ax1.plot(t, arr("vd_mps"), label="down")
        ax2.plot(t, arr("yaw_deg"), label="commanded yaw")
    for name, ax in (("p_coll", ax3), ("psi_t", None)):
        s = series["values"].get(name)
        if s and ax is not None:
            ax.plot(s["t_s"], [np.nan if v is None else v for v in s["value"]], label=name)
    ax1.set_ylabel("m/s")
    ax2.set_ylabel("deg")
    ax3.set_ylabel("p_coll")
    ax3.set_xlabel("time since the first frame [s]")
    for ax in (ax1, ax2, ax3):
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper right", fontsize=8)
    ax1.set_title(f"The stack's commands on the replayed bag ({t.size} setpoints)")
    fig.savefig(path, dpi=100)
    return path


@dataclass
class _Fed:
    """How the stack took the frames: answers, the first answered index, errors."""

    answered: int = 0
    first_answered: int | None = None
    no_setpoint: int = 0
    error: str | None = None
    landed_early: bool = False  # the stack finished its mission (exit 0) before the bag ended


def _make_peer(src: _Source, stack_port: int) -> PlaybackAutopilot:
    """The flight's tlog when there is one; else the recorded estimate; else hovering."""
    rec = src.record
    tlog = src.bag_dir.parent / "flight.tlog"
    if len(rec.t_ns) or (src.harness_bag and tlog.exists()):
        packets = autopilot_packets(tlog) if src.harness_bag and tlog.exists() else None
        return PlaybackAutopilot(stack_port, rec.t_ns, rec.est_position_ned, rec.est_velocity_ned,
                                 rec.est_yaw_ned_rad, tlog=packets)
    z = np.zeros((0, 3))
    return PlaybackAutopilot(stack_port, np.zeros(0, dtype=np.int64), z, z, np.zeros(0), hover=True)


def _stack_argv(src: _Source, stack_command: str | None, stack_port: int, camera_url: str, mono: str) -> list[str]:
    """The stack's command line: the flight's goal and mission flags (a camera bag: a goal 10 km
    ahead, so the stack keeps flying)."""
    from vehicle import frames as fr

    summary = src.record.summary
    start = np.asarray(summary.get("start_enu") or [0.0, 0.0, 0.0], dtype=float)
    goal = np.asarray(summary.get("goal_enu") or [0.0, 0.0, 0.0], dtype=float)
    goal_ned = fr.enu_to_ned(goal - start) if src.harness_bag else np.array([1e4, 0.0, 0.0])
    flown = _recorded_flags(summary)
    return stack_argv(
        shlex.split(stack_command) if stack_command else default_stack_command(),
        mavlink_port=stack_port, camera_url=camera_url, calibration=str(src.calibration),
        goal_ned=[float(x) for x in goal_ned], mono=mono, seed=int(summary.get("seed", 0)),
        altitude_m=float(flown["--altitude"]) if "--altitude" in flown else None,
        config=flown.get("--config"), baseline=flown.get("--baseline"),
    )


def _feed(src: _Source, peer: PlaybackAutopilot, server: FrameServer, stack: ManagedProcess, mono: str,
          frame_timeout_s: float, recorder: Any = None) -> _Fed:
    """Every frame set to the stack, one at a time, each after the telemetry up to its time
    (and into ``recorder``, a FlightRecorder, when given)."""
    fed = _Fed()
    try:
        stack.start()
        server.wait_for_client(90.0, alive=stack.alive)
        for i, (seq, cap, rgb, dep) in enumerate(src.frames):
            peer.stream_until(cap)
            imgs = [Image(c, ENC_RGB8, a) for c, a in sorted(rgb.items())]
            if mono == "oracle":
                imgs += [Image(c, ENC_DEPTH32F, a) for c, a in sorted(dep.items())]
            server.send_frame_set(seq, cap, imgs)
            if recorder is not None:
                recorder.add_images(cap, seq, left_rgb=rgb.get(0), right_rgb=rgb.get(1))
            ack = server.wait_ack(frame_timeout_s, service=peer.service, alive=stack.alive)
            if not ack.answered:
                continue
            fed.answered += 1
            fed.first_answered = i if fed.first_answered is None else fed.first_answered
            if not wait_for_setpoint(cap // 1_000_000, peer.has_setpoint, peer.service, wake=[peer.sock]):
                fed.no_setpoint += 1
    except (FrameTransportError, LockstepTimeout) as exc:
        fed.error = str(exc)
    finally:
        server.send_end()
        stack.wait(2.0)
        stack.stop(3.0)
        server.close()
        peer.close()
    if fed.error is not None and stack.returncode == 0:
        fed.error, fed.landed_early = None, True
    return fed


def _start_report(out_dir: Path) -> Any:
    """A FlightRecorder in ``out_dir`` for ``--report`` (an earlier replay's record there is replaced)."""
    import shutil

    from hil.record import FlightRecorder
    from hil.record.record import BAG_DIR, SIDECAR

    old = [out_dir / BAG_DIR, out_dir / SIDECAR]
    if any(p.exists() for p in old):
        if not (out_dir / "replay.json").exists():
            raise RecordError(f"{out_dir} holds a record that is not a replay's; choose another --out")
        shutil.rmtree(out_dir / BAG_DIR, ignore_errors=True)
        (out_dir / SIDECAR).unlink(missing_ok=True)
    return FlightRecorder(out_dir, images=True)


def _finish_report(recorder: Any, peer: PlaybackAutopilot, src: _Source, out_dir: Path) -> None:
    """The stack's commands and values into the record, then the report (index.html: the stack's
    values over time, what it saw, the time scrubber)."""
    from hil.report import write_report

    for ms, m in peer.commands:
        t = ms * 1_000_000
        recorder.add_command(t, t, vx=float(m.vx), vy=float(m.vy), vz=float(m.vz), yaw_rad=float(m.yaw),
                             yaw_rate_radps=float(m.yaw_rate), type_mask=int(m.type_mask),
                             frame=int(m.coordinate_frame))
    for name, series in sorted(peer.values.items()):
        for t, v in series:
            recorder.add_stack_value(t, name, v)
    record = recorder.close({"scenario": f"replay of {src.bag_dir}", "replay_of": str(src.bag_dir),
                             "time_offset_ns": src.time_offset_ns})
    write_report(record, None, out_dir)


@dataclass(frozen=True)
class _Verdict:
    share: float
    basis: str
    reasons: list[str]


def _judge(src: _Source, fed: _Fed, cmp: Any, min_answered: float, stack: ManagedProcess, log: Path) -> _Verdict:
    """Why the replay fails, if it does: an error, too few answers, setpoints off the recorded ones."""
    frames, has_recorded = src.frames, len(src.record.commands) > 0
    if has_recorded:  # the flight answered these frames; the rest (climb, landing) it skipped by design
        expected, got, basis = cmp.matched + cmp.missing, cmp.matched, "the frame sets the flight answered"
    else:  # before its first answer the stack arms and climbs: it answers nothing there by design
        expected = len(frames) - (fed.first_answered or 0)
        got, basis = fed.answered, "the frame sets from its first answer on"
    share = got / expected if expected else 0.0
    reasons = [] if fed.error is None else [fed.error]
    if share < min_answered and not fed.landed_early:
        reasons.append(
            f"the stack answered {got} of {basis} ({expected}; {100 * share:.0f} %; {len(frames)} in the bag), "
            f"fewer than the {100 * min_answered:.0f} % required (its last phase: {_last_phase(log) or 'unknown'}; "
            f"exit code {stack.returncode}; see {log})"
        )
    if has_recorded and not cmp.within(velocity_tol_mps=VELOCITY_TOL_MPS, yaw_tol_rad=math.radians(YAW_TOL_DEG)):
        reasons.append(f"setpoints differ from the recorded ones: {cmp.describe()}")
    return _Verdict(share, basis, reasons)


def run_replay(
    bag: Path,
    *,
    out: Path | None = None,
    stack_command: str | None = None,
    mono: str | None = None,
    calibration: Path | None = None,
    topics: CameraTopics | None = None,
    min_answered: float = MIN_ANSWERED,
    frame_timeout_s: float = 30.0,
    report: bool = False,
    quiet: bool = False,
) -> int:
    """Replay ``bag`` through the stack; 0 when the stack answered at least ``min_answered``
    of the frame sets and every recorded setpoint came back within tolerance.

    ``report``: also record the replay (cameras, the stack's view, values and commands) into
    ``out/bag`` and write ``out/index.html`` with what the stack saw and the time scrubber."""
    from hil.record import compare_commands

    bag = Path(bag)
    if not bag.exists():
        raise RecordError(f"{bag}: no such bag or report folder")
    if not 0.0 <= min_answered <= 1.0:
        raise RecordError(f"--min-answered {min_answered}: expected a share between 0 and 1")
    out_dir = out or Path("runs") / "replay" / (bag.parent.name if bag.name == "bag" else bag.name)
    out_dir.mkdir(parents=True, exist_ok=True)
    src = _open_source(bag, topics, calibration, out_dir)
    rec, frames = src.record, src.frames
    if not frames:
        raise RecordError(f"{src.bag_dir}: the bag has no camera frames")
    has_depth = any(dep for _s, _c, _r, dep in frames)
    eff_mono = mono or ("oracle" if has_depth else "cnn")
    if eff_mono == "oracle" and not has_depth:
        raise RecordError(f"{src.bag_dir}: --mono oracle needs depth images in the bag (record with record_depth)")
    stack_port = free_udp_port()
    peer = _make_peer(src, stack_port)
    server = FrameServer()
    argv = _stack_argv(src, stack_command, stack_port, server.url, eff_mono)
    stack = ManagedProcess(argv, out_dir / "stack.log", name="stack")
    recorder = _start_report(out_dir) if report else None
    if recorder is not None:
        server.on_view = recorder.add_view
    fed = _feed(src, peer, server, stack, eff_mono, frame_timeout_s, recorder)
    cmp = compare_commands(rec.commands, _command_track(peer.commands))
    v = _judge(src, fed, cmp, min_answered, stack, out_dir / "stack.log")
    has_recorded = len(rec.commands) > 0
    series = _series(src, peer.commands, peer.values)
    result = {
        "bag": str(src.bag_dir),
        "harness_bag": src.harness_bag,
        "topics": src.topics,
        "calibration": str(src.calibration),
        "time_offset_ns": src.time_offset_ns,
        "frames": len(frames),
        "answered": fed.answered,
        "first_answered_frame": fed.first_answered,
        "answered_share": v.share,
        "answered_share_of": v.basis,
        "answered_share_of_bag": fed.answered / len(frames),
        "min_answered": min_answered,
        "answered_without_setpoint": fed.no_setpoint,
        "mono": eff_mono,
        "recorded_setpoints": int(len(rec.commands)),
        "comparison": cmp.describe() if has_recorded else "no recorded setpoints: the stack's commands are reported",
        "matched": cmp.matched,
        "missing": cmp.missing,
        "extra": cmp.extra,
        "max_velocity_diff_mps": cmp.max_velocity_diff_mps,
        "rms_velocity_diff_mps": cmp.rms_velocity_diff_mps,
        "max_yaw_diff_deg": math.degrees(cmp.max_yaw_diff_rad),
        "tolerance": {"velocity_mps": VELOCITY_TOL_MPS, "yaw_deg": YAW_TOL_DEG},
        "commands": series,
        "stack_exit_code": stack.returncode,
        "error": fed.error,
        "reasons": v.reasons,
        "passed": not v.reasons,
    }
    (out_dir / "replay.json").write_text(json.dumps(result, indent=2))
    plot_commands(series, out_dir / "commands.png")
    if recorder is not None:
        _finish_report(recorder, peer, src, out_dir)
    if not quiet:
        print(f"replayed {len(frames)} frame sets from {src.bag_dir} ({eff_mono} depth); "
              f"the stack answered {fed.answered} ({100 * fed.answered / len(frames):.0f} % of the bag, "
              f"{100 * v.share:.0f} % of {v.basis})")
        print(cmp.describe() if has_recorded else f"no recorded setpoints; the stack's {len(peer.commands)} "
              f"commands: {out_dir / 'commands.png'}")
        for r in v.reasons:
            print(f"why: {r}")
        print(("PASS" if not v.reasons else "FAIL") + f": {out_dir / 'replay.json'}")
    return 0 if not v.reasons else 1
