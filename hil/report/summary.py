"""The one-screen summary of a flight: a pure function of its record."""

from __future__ import annotations

import io
import math
from typing import Any

import numpy as np

from hil.record.record import FlightRecord

# The summary keys every report carries, in display order, with their labels and units.
SUMMARY_FIELDS: tuple[tuple[str, str, str], ...] = (
    ("success", "success", ""),
    ("collision", "collision", ""),
    ("min_clearance_m", "minimum clearance", "m"),
    ("time_to_goal_s", "time to goal", "s"),
    ("path_length_m", "path length", "m"),
    ("stack_latency_p50_ms", "stack latency p50", "ms"),
    ("stack_latency_p95_ms", "stack latency p95", "ms"),
    ("frames_dropped", "frames dropped", ""),
    ("real_time_factor", "real-time factor", "×"),
)


def path_length_m(positions: np.ndarray) -> float:
    """Length of the polyline through the true positions (3-D, metres)."""
    p = np.asarray(positions, dtype=float).reshape(-1, 3)
    if len(p) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


def time_to_goal_s(record: FlightRecord, goal_enu: Any, radius_m: float) -> float | None:
    """First sim time (s, from the first sample) at which the true position is within
    ``radius_m`` of the goal horizontally (the runner's and hil.checks' definition)."""
    if goal_enu is None or len(goal_enu) < 2 or len(record.t_ns) == 0:
        return None
    d = np.linalg.norm(record.truth_position_enu[:, :2] - np.asarray(goal_enu[:2], dtype=float), axis=1)
    hit = np.nonzero(d <= radius_m)[0]
    return None if len(hit) == 0 else float(record.t_ns[hit[0]] / 1e9)


def _finite_or_none(x: Any) -> float | None:
    if x is None:
        return None
    try:
        f = float(x)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def summarize(record: FlightRecord) -> dict[str, Any]:
    """The flight's summary: what the record shows, merged over the runner's summary.

    Computed from the record: collision(s), minimum clearance, goal reached and time to goal
    (when the summary names ``goal_enu``; radius ``goal_radius_m``, default 1 m), path length,
    stack latency p50/p95 (the stack's ``lat_ms`` values, linear-interpolated percentiles),
    frames sent, sim time. Taken from the runner's summary when it has them, else derived:
    ``frames_dropped`` (else: frame sets missing a camera), ``real_time_factor`` (else
    ``sim_time_s / wall_time_s``), ``success`` (else goal reached and no collision). Every
    other key of the runner's summary is passed through.
    """
    given = dict(record.summary)
    out: dict[str, Any] = dict(given)
    clearance = np.asarray(record.min_clearance_m, dtype=float)
    clearance = clearance[np.isfinite(clearance)]
    lat = record.value("lat_ms").value
    lat = lat[np.isfinite(lat)]
    goal = given.get("goal_enu")
    radius = _finite_or_none(given.get("goal_radius_m"))
    t_goal = time_to_goal_s(record, goal, 1.0 if radius is None else radius)
    sim_s = record.duration_ns / 1e9
    out.update(
        collision=bool(record.collisions),
        collisions=len(record.collisions),
        min_clearance_m=float(clearance.min()) if len(clearance) else None,
        path_length_m=path_length_m(record.truth_position_enu),
        stack_latency_p50_ms=float(np.percentile(lat, 50)) if len(lat) else None,
        stack_latency_p95_ms=float(np.percentile(lat, 95)) if len(lat) else None,
        frames_sent=len(record.frames),
        sim_time_s=_finite_or_none(given.get("sim_time_s")) or sim_s,
        record_complete=record.complete,
    )
    if goal is not None:
        out["goal_reached"] = t_goal is not None
        out["time_to_goal_s"] = t_goal
    else:
        out.setdefault("goal_reached", None)
        out.setdefault("time_to_goal_s", None)
    if given.get("frames_dropped") is None:
        want = {s for imgs in record.frames.images for s in imgs if s.endswith("_rgb")}
        out["frames_dropped"] = sum(1 for imgs in record.frames.images if not want <= set(imgs))
    rtf = _finite_or_none(given.get("real_time_factor"))
    wall = _finite_or_none(given.get("wall_time_s"))
    if rtf is None and wall:
        rtf = out["sim_time_s"] / wall
    out["real_time_factor"] = rtf
    if given.get("success") is None:
        out["success"] = bool(out.get("goal_reached")) and not out["collision"]
    return out


def _fmt(key: str, v: Any, unit: str) -> str:
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if not math.isfinite(v):
            return "—"
        if key == "real_time_factor":
            return f"{v:.2f}×"
        return f"{v:.2f} {unit}".rstrip()
    return f"{v} {unit}".rstrip()


def summary_rows(summary: dict[str, Any]) -> list[tuple[str, str]]:
    """(label, formatted value) for the standard fields (shared by the text and HTML views)."""
    rows = [(label, _fmt(k, summary.get(k), unit)) for k, label, unit in SUMMARY_FIELDS]
    if summary.get("collisions"):
        rows[1] = (rows[1][0], f"yes ({summary['collisions']} contacts)")
    return rows


def format_summary(summary: dict[str, Any]) -> str:
    """The one-screen summary as plain text (a rich table, no colour codes)."""
    from rich.console import Console
    from rich.table import Table

    title = "flight"
    if summary.get("scenario") is not None:
        title = f"{summary['scenario']}" + (f" (seed {summary['seed']})" if "seed" in summary else "")
    if "passed" in summary:
        title += " — PASS" if summary["passed"] else " — FAIL"
    table = Table(title=title, show_header=False, title_justify="left")
    table.add_column("what")
    table.add_column("value", justify="right")
    for label, value in summary_rows(summary):
        table.add_row(label, value)
    buf = io.StringIO()
    console = Console(file=buf, width=100, force_terminal=False, color_system=None, no_color=True)
    console.print(table)
    for f in summary.get("failures") or []:
        console.print(f"  ✗ {f}", markup=False, highlight=False, soft_wrap=True)
    if summary.get("error"):
        console.print(f"  error: {summary['error']}", markup=False, highlight=False, soft_wrap=True)
    return buf.getvalue().rstrip("\n")
