"""``hil replay BAG``: the camera topics of a bag, fed to the stack open loop.

The stack runs with its normal command line. It reads the bag's frames over the same TCP
frame transport as in flight, in capture order, one frame set at a time (lockstep: the next
set goes out when the stack has acked the last one). On MAVLink it talks to a *playback
autopilot*: a small PX4-like peer that streams the recorded state estimate (LOCAL_POSITION_NED,
ATTITUDE at the recorded times, never newer than the frame being processed), accepts arming,
take-off, OFFBOARD and land, and reports them in its HEARTBEAT. Nothing is simulated: the
vehicle's motion is the recorded one whatever the stack commands (open loop). At the end the
stack's setpoints are compared with the recorded ones, frame by frame.

A bag of real camera data with the same topics works too (no estimate: the playback autopilot
then reports the vehicle at rest at the origin at the stack's altitude).
"""

from __future__ import annotations

import contextlib
import json
import math
import shlex
import socket
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from hil.errors import FrameTransportError, HilError, LockstepTimeout
from hil.frames_server import ENC_DEPTH32F, ENC_RGB8, FrameServer, Image
from hil.process import ManagedProcess
from hil.runner.flight import free_udp_port

PX4_MAIN_AUTO = 4
PX4_MAIN_OFFBOARD = 6
PX4_SUB_LOITER = 3
PX4_SUB_TAKEOFF = 2
PX4_SUB_LAND = 6


class _Writer:
    def __init__(self, peer: PlaybackAutopilot) -> None:
        self._peer = peer

    def write(self, buf: bytes) -> None:
        self._peer._sendto(bytes(buf))


@dataclass
class PlaybackAutopilot:
    """A PX4-like MAVLink peer that plays a recorded estimate back and accepts the stack's commands."""

    stack_port: int
    t_ns: Any  # recorded sample times
    pos_ned: Any
    vel_ned: Any
    yaw_ned: Any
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
        self._idx = 0
        self._last_hb_ns: int | None = None

    def _sendto(self, buf: bytes) -> None:
        with contextlib.suppress(OSError):  # nobody listening yet
            self.sock.sendto(buf, ("127.0.0.1", self.stack_port))

    def _custom_mode(self) -> int:
        return (self.main_mode << 16) | (self.sub_mode << 24 if self.main_mode == PX4_MAIN_AUTO else 0)

    def stream_until(self, t_ns: int) -> None:
        """Telemetry of every recorded sample up to ``t_ns``, and a 1 Hz heartbeat."""
        if self._last_hb_ns is None or t_ns - self._last_hb_ns >= 1_000_000_000:
            self._heartbeat()
            self._last_hb_ns = t_ns
        n = len(self.t_ns)
        while self._idx < n and int(self.t_ns[self._idx]) <= t_ns:
            i = self._idx
            ms = int(self.t_ns[i]) // 1_000_000
            p, v = self.pos_ned[i], self.vel_ned[i]
            self.mav.local_position_ned_send(ms, *(float(x) for x in p), *(float(x) for x in v))
            self.mav.attitude_send(ms, 0.0, 0.0, float(self.yaw_ned[i]), 0.0, 0.0, 0.0)
            on_ground = -float(p[2]) < 0.15
            landed = mavlink.MAV_LANDED_STATE_ON_GROUND if on_ground else mavlink.MAV_LANDED_STATE_IN_AIR
            self.mav.extended_sys_state_send(mavlink.MAV_VTOL_STATE_MC, landed)
            self._idx += 1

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

    def _handle(self, m: Any) -> None:
        mtype = m.get_type()
        if mtype == "COMMAND_LONG":
            result = mavlink.MAV_RESULT_ACCEPTED
            if m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
                self.armed = m.param1 > 0.5
            elif m.command == mavlink.MAV_CMD_NAV_TAKEOFF:
                self.main_mode, self.sub_mode = PX4_MAIN_AUTO, PX4_SUB_TAKEOFF
            elif m.command == mavlink.MAV_CMD_NAV_LAND:
                self.main_mode, self.sub_mode = PX4_MAIN_AUTO, PX4_SUB_LAND
            elif m.command == mavlink.MAV_CMD_DO_SET_MODE:
                self.main_mode, self.sub_mode = int(m.param2), int(m.param3)
            else:
                result = mavlink.MAV_RESULT_UNSUPPORTED
            self.mav.command_ack_send(m.command, result)
            self._heartbeat()
        elif mtype == "SET_POSITION_TARGET_LOCAL_NED":
            self.commands.append((int(m.time_boot_ms), m))
        elif mtype == "NAMED_VALUE_FLOAT":
            name = (m.name.decode() if isinstance(m.name, bytes) else str(m.name)).rstrip("\x00")
            self.values.setdefault(name, []).append((int(m.time_boot_ms) * 1_000_000, float(m.value)))

    def close(self) -> None:
        self.sock.close()


def run_replay(
    bag: Path,
    *,
    out: Path | None = None,
    stack_command: str | None = None,
    mono: str | None = None,
    calibration: Path | None = None,
    frame_timeout_s: float = 30.0,
    quiet: bool = False,
) -> int:
    """Replay ``bag`` through the stack; 0 when every recorded setpoint came back within tolerance."""
    import sys

    from hil.record import (
        CommandTrack,
        compare_commands,
        iter_camera_frames,
        load_record,
        resolve_bag,
    )

    bag = Path(bag)
    if not bag.exists():
        raise HilError(f"{bag}: no such bag or report folder")
    bag_dir = resolve_bag(bag)
    report_dir = bag_dir.parent
    rec = load_record(report_dir if (report_dir / "flight.jsonl").exists() else bag_dir)
    calib = calibration or (report_dir / "rig.yaml")
    if not Path(calib).exists():
        raise HilError(f"no rig calibration next to the bag ({calib}); pass --calibration")
    out_dir = out or Path("runs") / "replay" / report_dir.name
    out_dir.mkdir(parents=True, exist_ok=True)
    summary = rec.summary
    frames = list(iter_camera_frames(bag_dir))
    if not frames:
        raise HilError(f"{bag_dir}: the bag has no camera frames")
    has_depth = any(dep for _s, _c, _r, dep in frames)
    eff_mono = mono or ("oracle" if has_depth else "cnn")
    if eff_mono == "oracle" and not has_depth:
        raise HilError(f"{bag_dir}: --mono oracle needs depth images in the bag (record with record_depth)")
    start = np.asarray(summary.get("start_enu") or [0.0, 0.0, 0.0], dtype=float)
    goal = np.asarray(summary.get("goal_enu") or [0.0, 0.0, 0.0], dtype=float)
    from vehicle import frames as fr

    goal_ned = fr.enu_to_ned(goal - start)
    stack_port = free_udp_port()
    if len(rec.t_ns):
        peer = PlaybackAutopilot(stack_port, rec.t_ns, rec.est_position_ned, rec.est_velocity_ned, rec.est_yaw_ned_rad)
    else:
        z = np.zeros((1, 3))
        peer = PlaybackAutopilot(stack_port, np.zeros(1, dtype=np.int64), z, z, np.zeros(1))
    server = FrameServer()
    argv = shlex.split(stack_command) if stack_command else [sys.executable, "-m", "avoidance"]
    argv += [
        "--mavlink", f"udpin:127.0.0.1:{stack_port}",
        "--camera", server.url,
        "--calibration", str(calib),
        "--goal", f"{goal_ned[0]:.3f},{goal_ned[1]:.3f}",
        "--mono", eff_mono,
        "--seed", str(summary.get("seed", 0)),
    ]
    stack = ManagedProcess(argv, out_dir / "stack.log", name="stack")
    answered = 0
    error: str | None = None
    try:
        stack.start()
        server.wait_for_client(90.0, alive=stack.alive)
        for seq, cap, rgb, dep in frames:
            peer.stream_until(cap)
            imgs = [Image(c, ENC_RGB8, a) for c, a in sorted(rgb.items())]
            if eff_mono == "oracle":
                imgs += [Image(c, ENC_DEPTH32F, a) for c, a in sorted(dep.items())]
            server.send_frame_set(seq, cap, imgs)
            ack = server.wait_ack(frame_timeout_s, service=peer.service, alive=stack.alive)
            answered += int(ack.answered)
            deadline = time.monotonic() + 0.5
            while ack.answered and not any(ms == cap // 1_000_000 for ms, _ in peer.commands[-3:]):
                peer.service()
                if time.monotonic() > deadline:
                    break
                time.sleep(0.0002)
    except (FrameTransportError, LockstepTimeout) as exc:
        error = str(exc)
    finally:
        server.send_end()
        stack.wait(2.0)
        stack.stop(3.0)
        server.close()
        peer.close()
    if error is not None and stack.returncode == 0:
        error = None  # the stack finished its mission (landed) before the bag ended
    cmds = peer.commands
    replayed = CommandTrack(
        t_applied_ns=np.array([ms * 1_000_000 for ms, _ in cmds], dtype=np.int64),
        capture_ns=np.array([ms * 1_000_000 for ms, _ in cmds], dtype=np.int64),
        velocity_ned=np.array([[m.vx, m.vy, m.vz] for _ms, m in cmds], dtype=float).reshape(-1, 3),
        yaw_rad=np.array([m.yaw for _ms, m in cmds], dtype=float),
        yaw_rate_radps=np.array([m.yaw_rate for _ms, m in cmds], dtype=float),
        type_mask=np.array([m.type_mask for _ms, m in cmds], dtype=np.int64),
        frame=np.array([m.coordinate_frame for _ms, m in cmds], dtype=np.int64),
    )
    cmp = compare_commands(rec.commands, replayed)
    ok = error is None and cmp.within(velocity_tol_mps=0.25, yaw_tol_rad=math.radians(10))
    result = {
        "bag": str(bag_dir),
        "frames": len(frames),
        "answered": answered,
        "mono": eff_mono,
        "comparison": cmp.describe(),
        "matched": cmp.matched,
        "missing": cmp.missing,
        "extra": cmp.extra,
        "max_velocity_diff_mps": cmp.max_velocity_diff_mps,
        "rms_velocity_diff_mps": cmp.rms_velocity_diff_mps,
        "max_yaw_diff_deg": math.degrees(cmp.max_yaw_diff_rad),
        "tolerance": {"velocity_mps": 0.25, "yaw_deg": 10.0},
        "stack_exit_code": stack.returncode,
        "error": error,
        "passed": ok,
    }
    (out_dir / "replay.json").write_text(json.dumps(result, indent=2))
    if not quiet:
        print(f"replayed {len(frames)} frame sets from {bag_dir} ({eff_mono} depth)")
        print(cmp.describe())
        if error:
            print(f"error: {error}")
        print(("PASS" if ok else "FAIL") + f": {out_dir / 'replay.json'}")
    return 0 if ok else 1
