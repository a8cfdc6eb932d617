"""A deterministic synthetic flight for the recorder tests (no simulator needed)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from hil.record import FlightRecorder

DT_NS = 20_000_000  # 50 Hz state
FRAME_EVERY = 4  # 12.5 Hz frame sets
H, W = 12, 16
ORIGIN_ENU = (-10.5, 0.25, 0.05)  # where the autopilot's local NED frame starts


def image(seq: int, cam: int) -> np.ndarray:
    """Pixels that are a pure function of (seq, cam), to check the replay bit for bit."""
    rng = np.random.default_rng(seq * 2 + cam)
    return rng.integers(0, 256, size=(H, W, 3), dtype=np.uint8)


def depth(seq: int, cam: int) -> np.ndarray:
    return np.full((H, W), 1.0 + seq + 0.5 * cam, dtype=np.float32)


def state(k: int) -> dict[str, Any]:
    t = k * DT_NS / 1e9
    yaw = 0.3 * t  # ENU yaw of the body
    return {
        "truth_position_enu": [1.5 * t, math.sin(t), 2.0 + 0.1 * t],
        "truth_velocity_enu": [1.5, math.cos(t), 0.1],
        "truth_quat_xyzw": [0.02, -0.01, math.sin(yaw / 2), math.cos(yaw / 2)],
        "est_position_ned": [math.sin(t) + 0.01, 1.5 * t, -2.0],
        "est_velocity_ned": [math.cos(t), 1.5, -0.1],
        "est_yaw_ned_rad": math.pi / 2 - yaw,
        "min_clearance_m": 5.0 - 0.1 * t,
    }


def write_step(rec: FlightRecorder, k: int, *, drop_right_every: int = 5) -> None:
    t = k * DT_NS
    if k == 0:
        rec.set_estimate_origin(ORIGIN_ENU)
    rec.add_state(t, **state(k))
    if k % FRAME_EVERY == 0:
        seq = k // FRAME_EVERY
        right = None if seq % drop_right_every == 3 else image(seq, 1)
        rec.add_images(t, seq, left_rgb=image(seq, 0), right_rgb=right,
                       left_depth=depth(seq, 0), right_depth=depth(seq, 1))
        rec.add_command(t + 80_000_000, t, vx=1.0 + 0.01 * seq, vy=-0.5, vz=0.0,
                        yaw_rad=0.1 * seq, yaw_rate_radps=math.nan, type_mask=0x9C7, frame=1)
        rec.add_stack_value(t, "p_coll", min(1.0, 0.05 * seq))
        rec.add_stack_value(t, "v_d", 2.0 - 0.02 * seq)
        rec.add_stack_value(t, "lat_ms", 10.0 + seq % 7)
    if k == 30:
        rec.add_event(t, "mode", "OFFBOARD")
    if k == 60:
        rec.add_collision(t, [1.8, 0.9, 2.2], "tree_3")
