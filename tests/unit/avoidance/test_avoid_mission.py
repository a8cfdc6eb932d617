"""The stack as a subprocess against a scripted PX4-like peer: a whole mission, lockstep
acks, exit codes."""

from __future__ import annotations

import subprocess
import sys
import threading
from pathlib import Path

import pytest
from scripted_peer import ScriptedPeer, free_udp_port

from avoidance.calibration import RigCalibration
from avoidance.camera import wire
from avoidance.errors import ExitCode
from avoidance.mavlink_client import mavlink
from avoidance.synthetic import Panel, Scene, render

CALIB = RigCalibration.symmetric(width=160, height=120)
SCENE = Scene(panels=[Panel(2.5, -0.3, 0.1, -0.4, 0.4), Panel(4.0, 0.2, 1.0, -1.0, 1.0)], far_wall_m=8.0, texture_seed=3)
RGB, DEPTH = render(SCENE, CALIB)


def frame_set(k: int, drop: set[int] | None = None) -> list[bytes]:
    t = k * 100_000_000
    parts = []
    cams = [c for c in (0, 1) if c not in (drop or set())]
    items = [(c, wire.ENC_RGB8, RGB[c]) for c in cams] + [(c, wire.ENC_DEPTH32F, DEPTH[c]) for c in cams]
    # texture varies per frame so the frozen-content check does not fire
    for i, (c, enc, data) in enumerate(items):
        d = data.copy()
        if enc == wire.ENC_RGB8:
            d[0, k % d.shape[1]] ^= 1
        parts.append(wire.encode_image(c, enc, k, t, d, last=i == len(items) - 1))
    if not parts:
        parts.append(wire.pack_header(wire.Header(wire.MAGIC_FRAME, 1, 0, 0, wire.FLAG_LAST, k, t, 0, 0, 0)))
    return parts


def run_stack(tmp_path: Path, peer: ScriptedPeer, mav_port: int, steps: int, goal: str = "6,0") -> int:
    calib = tmp_path / "rig.yaml"
    CALIB.to_yaml(calib)
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("mavlink: {autopilot_timeout_s: 20, command_ack_timeout_s: 10, camera_startup_timeout_s: 20}\n")
    th = threading.Thread(target=peer.serve, args=(steps, 90.0), daemon=True)
    th.start()
    proc = subprocess.run(
        [
            sys.executable, "-m", "avoidance", "--config", str(cfg), "--calibration", str(calib),
            "--mavlink", f"udpin:127.0.0.1:{mav_port}", "--camera", f"tcp://127.0.0.1:{peer.frame_port}",
            "--goal", goal, "--mono", "oracle", "--seed", "1", "--log-level", "INFO",
        ],
        capture_output=True, text=True, timeout=120,
    )
    th.join(timeout=10)
    (tmp_path / "stack.log").write_text(proc.stderr)
    return proc.returncode


@pytest.mark.slow
def test_full_mission_reaches_goal_and_lands(tmp_path: Path) -> None:
    port = free_udp_port()
    peer = ScriptedPeer(port, lambda k, pos, yaw: frame_set(k))
    rc = run_stack(tmp_path, peer, port, steps=200)
    log = peer.log
    assert rc == int(ExitCode.OK), (tmp_path / "stack.log").read_text()[-3000:]
    assert (1, 196) in log.heartbeats_from
    # lockstep: exactly one ack per frame set, in order, answered ones after their setpoint
    seqs = [a[0] for a in log.acks]
    assert seqs == sorted(seqs) and len(seqs) == len(set(seqs))
    assert log.ack_without_setpoint == []
    assert any(a[2] == wire.ACK_ANSWERED for a in log.acks)
    assert not log.offboard_before_setpoint
    cmds = log.commands
    assert cmds.index(mavlink.MAV_CMD_COMPONENT_ARM_DISARM) < cmds.index(mavlink.MAV_CMD_NAV_TAKEOFF)
    assert cmds.index(mavlink.MAV_CMD_NAV_TAKEOFF) < cmds.index(mavlink.MAV_CMD_DO_SET_MODE)
    assert cmds[-1] == mavlink.MAV_CMD_NAV_LAND
    n, e, d = log.final_position
    assert abs(n - 6.0) < 1.5 and abs(e) < 1.5 and d > -0.1
    for name in ("p_coll", "v_d", "psi_t", "delta_h", "delta_v", "scale_s", "offset_t", "lat_ms"):
        assert name in log.named
    assert all(0.0 <= p <= 1.0 for p in log.named["p_coll"])
    # the oracle's unknown scale 1.7 / offset 0.6 is recovered
    s, t = log.named["scale_s"][-1], log.named["offset_t"][-1]
    assert s == pytest.approx(1.7, rel=0.15)
    d_hat = (3.0 - 0.6) / 1.7
    assert s * d_hat + t == pytest.approx(3.0, rel=0.05)


@pytest.mark.slow
def test_arming_refused_exits_with_its_code(tmp_path: Path) -> None:
    port = free_udp_port()
    peer = ScriptedPeer(port, lambda k, pos, yaw: frame_set(k), refuse={mavlink.MAV_CMD_COMPONENT_ARM_DISARM})
    rc = run_stack(tmp_path, peer, port, steps=60)
    assert rc == int(ExitCode.ARMING_REFUSED)
    assert all(a[2] == wire.ACK_SKIPPED for a in peer.log.acks)


@pytest.mark.slow
def test_both_cameras_dropped_commands_zero_velocity_and_critical(tmp_path: Path) -> None:
    port = free_udp_port()
    # cameras drop for good once flying (k >= 40): the stack must stop and report CRITICAL
    peer = ScriptedPeer(port, lambda k, pos, yaw: frame_set(k, drop={0, 1} if k >= 40 else None))
    rc = run_stack(tmp_path, peer, port, steps=70, goal="50,0")
    assert rc == int(ExitCode.STREAM_ENDED)
    assert peer.log.critical_heartbeats >= 1
    assert peer.log.ack_without_setpoint == []
    assert peer.vel_sp.tolist() == [0.0, 0.0, 0.0]
