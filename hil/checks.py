"""Checks of a flight: pure functions of its record, ``check_x(record, ...) -> list of failures``.

Recording and judging stay apart: a check never looks at the live simulation, so the same
check can judge a flight flown today, a bag from last month, or a record loaded after a crash.
"""

from __future__ import annotations

from typing import Any

import numpy as np

FAILSAFE_WORDS = ("failsafe", "offboard lost", "offboard signal lost", "link lost")


def check_collision(record: Any) -> list[str]:
    """No contact with any obstacle (or the ground outside take-off and landing)."""
    if not record.collisions:
        return []
    c = record.collisions[0]
    x, y, z = c.position_enu
    return [f"collision with {c.other} at t={c.t_ns / 1e9:.2f} s, ENU ({x:.2f}, {y:.2f}, {z:.2f}) m ({len(record.collisions)} contacts)"]


#: Sectors of the first contact's bearing off the nose: front within 45 deg, side to 135 deg.
CONTACT_SECTORS = ("front", "side", "rear")


def _wrap_deg(a: float) -> float:
    return float((a + 180.0) % 360.0 - 180.0)


def contact_geometry(record: Any) -> dict[str, Any] | None:
    """How the first contact happened, from the truth at that instant (None: no contact).

    ``bearing_nose_deg``: the contact point off the vehicle's nose, horizontally, positive to the
    left (FLU); ``sector``: front (|bearing| <= 45 deg), side (<= 135 deg) or rear, or None when
    the contact point is the vehicle's centre. ``speed_mps``: horizontal speed;
    ``bearing_velocity_deg``: the contact point off the horizontal velocity (None below 0.1 m/s);
    ``closing_mps``: the velocity's component toward the contact point (> 0: the vehicle flew
    into it; <= 0: it was brushed sideways or something moved into it).
    """
    if not record.collisions or len(record.t_ns) == 0:
        return None
    c = record.collisions[0]
    t = np.asarray(record.t_ns)
    i = int(np.clip(np.searchsorted(t, c.t_ns, side="right") - 1, 0, len(t) - 1))
    p = np.asarray(record.truth_position_enu[i], dtype=float)
    v = np.asarray(record.truth_velocity_enu[i], dtype=float)[:2]
    qx, qy, qz, qw = (float(x) for x in record.truth_quat_xyzw[i])
    heading = np.degrees(np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz)))
    d = np.asarray(c.position_enu, dtype=float)[:2] - p[:2]
    r = float(np.hypot(*d))
    speed = float(np.hypot(*v))
    out: dict[str, Any] = {"t_s": round(c.t_ns / 1e9, 3), "other": c.other, "speed_mps": round(speed, 3),
                           "bearing_nose_deg": None, "bearing_velocity_deg": None, "closing_mps": None,
                           "sector": None}
    if r > 1e-6:
        b = np.degrees(np.arctan2(d[1], d[0]))
        nose = _wrap_deg(b - heading)
        out["bearing_nose_deg"] = round(nose, 1)
        out["sector"] = CONTACT_SECTORS[0 if abs(nose) <= 45.0 else 1 if abs(nose) <= 135.0 else 2]
        out["closing_mps"] = round(float(v @ d) / r, 3)
        if speed >= 0.1:
            out["bearing_velocity_deg"] = round(_wrap_deg(b - np.degrees(np.arctan2(v[1], v[0]))), 1)
    return out


def time_to_goal_s(record: Any) -> float | None:
    """First sim time (s) at which the true position is within the goal radius (horizontally)."""
    goal = record.summary.get("goal_enu")
    radius = float(record.summary.get("goal_radius_m", 1.0))
    if not goal or len(record.t_ns) == 0:
        return None
    d = np.linalg.norm(record.truth_position_enu[:, :2] - np.asarray(goal[:2], dtype=float), axis=1)
    hit = np.nonzero(d <= radius)[0]
    return None if len(hit) == 0 else float(record.t_ns[hit[0]] / 1e9)


def check_goal(record: Any, within_s: float | None = None) -> list[str]:
    """The vehicle reached the goal (within ``within_s`` of sim time when given)."""
    t = time_to_goal_s(record)
    if t is None:
        goal = record.summary.get("goal_enu")
        if goal and len(record.t_ns):
            d = np.linalg.norm(record.truth_position_enu[:, :2] - np.asarray(goal[:2], dtype=float), axis=1)
            return [f"goal not reached (closest {float(d.min()):.2f} m)"]
        return ["goal not reached (no trajectory recorded)"]
    if within_s is not None and t > within_s:
        return [f"goal reached after {t:.1f} s, later than {within_s:.1f} s"]
    return []


def left_field(record: Any, size_m: tuple[float, float]) -> bool:
    """Whether the true path ever left the world rectangle ``size_m`` centred on the origin
    (ENU), i.e. the vehicle flew around the obstacles instead of through them."""
    if len(record.t_ns) == 0:
        return False
    xy = np.asarray(record.truth_position_enu, dtype=float)[:, :2]
    half = np.asarray(size_m, dtype=float) / 2.0
    return bool(np.any(np.abs(xy) > half))


def path_ratio(record: Any) -> float | None:
    """True path length over the straight start-goal distance (None when undefined)."""
    start, goal = record.summary.get("start_enu"), record.summary.get("goal_enu")
    if not start or not goal or len(record.t_ns) < 2:
        return None
    straight = float(np.hypot(goal[0] - start[0], goal[1] - start[1]))
    if straight <= 0:
        return None
    xy = np.asarray(record.truth_position_enu, dtype=float)[:, :2]
    return float(np.sum(np.linalg.norm(np.diff(xy, axis=0), axis=1)) / straight)


def check_clearance(record: Any, min_m: float) -> list[str]:
    """The minimum distance to any obstacle never fell below ``min_m``."""
    c = np.asarray(record.min_clearance_m, dtype=float)
    c = c[np.isfinite(c)]
    if len(c) == 0:
        return []
    worst = float(c.min())
    return [] if worst >= min_m else [f"minimum clearance {worst:.2f} m below {min_m:.2f} m"]


def check_latency(record: Any, p95_ms: float) -> list[str]:
    """The stack's own processing time per frame (lat_ms) at the 95th percentile."""
    lat = record.value("lat_ms").value
    if len(lat) == 0:
        return ["the stack reported no latency values"]
    p95 = float(np.percentile(lat, 95))
    return [] if p95 <= p95_ms else [f"stack latency p95 {p95:.1f} ms above {p95_ms:.1f} ms"]


def check_failsafe(record: Any, within_s: float = 2.0) -> list[str]:
    """After the stack was lost, the autopilot's failsafe acted within ``within_s`` and it landed."""
    lost = [e for e in record.events if e.kind in ("stack_exit", "stack_hung", "stack_lost") or "stack killed" in e.text or "stack hung" in e.text]
    if not lost:
        return ["the stack was never lost, so no failsafe was exercised"]
    t0 = lost[0].t_ns
    fs = [e for e in record.events if e.t_ns >= t0 and any(w in e.text.lower() for w in FAILSAFE_WORDS)]
    out: list[str] = []
    if not fs:
        out.append("no failsafe event after the stack was lost")
    elif (fs[0].t_ns - t0) / 1e9 > within_s:
        out.append(f"failsafe after {(fs[0].t_ns - t0) / 1e9:.2f} s, later than {within_s:.2f} s")
    if len(record.truth_position_enu) and record.truth_position_enu[-1, 2] > 0.3:
        out.append(f"vehicle still airborne at the end (z {record.truth_position_enu[-1, 2]:.2f} m)")
    return out


def judge(scenario: Any, record: Any, summary: dict[str, Any]) -> list[str]:
    """Every failure of a flight against its scenario's pass criteria."""
    if record is None:
        return [f"no record ({summary.get('error') or 'flight did not run'})"]
    pc = scenario.pass_criteria
    failures: list[str] = []
    if summary.get("error"):
        failures.append(f"harness error: {summary['error']}")
    if pc.no_collision:
        failures += check_collision(record)
    if pc.goal_within_s is not None:
        failures += check_goal(record, pc.goal_within_s)
    if pc.min_clearance_m is not None:
        failures += check_clearance(record, pc.min_clearance_m)
    if pc.max_latency_p95_ms is not None:
        failures += check_latency(record, pc.max_latency_p95_ms)
    if pc.expect_failsafe:
        failures += check_failsafe(record)
    return failures
