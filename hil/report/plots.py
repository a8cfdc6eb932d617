"""The report's figures (matplotlib, Agg canvas; no pyplot global state).

- trajectory: top-down view over the obstacle map (paper Fig. 11 and 13a)
- heading/velocity: v_d and psi_t over time (Fig. 13b)
- collision probability against velocity (Fig. 12b)
- clearance and altitude over time

The world is vehicle.worlds.World, read duck-typed: ``obstacles`` (each with ``kind`` in
cylinder/box/capsule, ``position_enu_m`` centre, ``size_m`` full extents, ``radius_m``,
``height_m``, ``yaw_rad``, ``motion`` and ``position_at(t_ns)``), ``start_enu_m``,
``goal_enu_m``, ``bounds_min_enu_m``/``bounds_max_enu_m`` and ``flight_altitude_m``.
Missing attributes are skipped, so a record without its world (None) still plots.
Obstacles the flight altitude does not meet (3-D beams and overhangs above it, low boxes
below it) are drawn light and hatched: the drone can pass over or under them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch, Polygon

from hil.record.record import FlightRecord
from vehicle.frames import matrix_to_euler_rpy, quat_xyzw_to_matrix, wrap_pi

DPI = 110
C_TRUTH = "#1a7f37"
C_EST = "#0969da"
C_CMD = "#8250df"
C_OBST = "#6e7781"
C_COLL = "#cf222e"


def _save(fig: Figure, path: Path) -> Path:
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=DPI)
    return path


def _vec(x: Any) -> np.ndarray | None:
    if x is None:
        return None
    a = np.asarray(x, dtype=float).reshape(-1)
    return a if len(a) >= 2 and np.isfinite(a[:2]).all() else None


def world_start_goal(world: Any, summary: dict[str, Any]) -> tuple[np.ndarray | None, np.ndarray | None]:
    start = goal = None
    if world is not None:
        start = _vec(getattr(world, "start_enu_m", getattr(world, "start", None)))
        goal = _vec(getattr(world, "goal_enu_m", getattr(world, "goal", None)))
    if start is None:
        start = _vec(summary.get("start_enu"))
    if goal is None:
        goal = _vec(summary.get("goal_enu"))
    return start, goal


def world_bounds(world: Any) -> tuple[float, float, float, float] | None:
    """(xmin, xmax, ymin, ymax) from ``world.bounds`` in any of the usual shapes."""
    if world is None:
        return None
    lo, hi = getattr(world, "bounds_min_enu_m", None), getattr(world, "bounds_max_enu_m", None)
    if lo is not None and hi is not None:
        return float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])
    b = getattr(world, "bounds", None)
    if b is None:
        return None
    for lo_name, hi_name in (("min_enu", "max_enu"), ("lo", "hi"), ("min", "max"), ("min_m", "max_m")):
        lo, hi = getattr(b, lo_name, None), getattr(b, hi_name, None)
        if lo is not None and hi is not None:
            return float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])
    try:
        a = np.asarray(b, dtype=float)
    except (TypeError, ValueError):
        return None
    if a.shape == (2, 2) or a.shape == (2, 3):  # [[xmin, ymin(, zmin)], [xmax, ymax(, zmax)]]
        return float(a[0, 0]), float(a[1, 0]), float(a[0, 1]), float(a[1, 1])
    if a.shape == (4,):  # xmin, xmax, ymin, ymax
        return float(a[0]), float(a[1]), float(a[2]), float(a[3])
    return None


def _obstacle_patch(o: Any, centre: np.ndarray, **style: Any) -> Any:
    kind = str(getattr(o, "kind", "cylinder"))
    if kind == "box":
        size = np.asarray(getattr(o, "size_m", (1.0, 1.0, 1.0)), dtype=float)
        yaw = float(getattr(o, "yaw_rad", 0.0))
        hx, hy = size[0] / 2, size[1] / 2
        c, s = math.cos(yaw), math.sin(yaw)
        corners = [(centre[0] + c * x - s * y, centre[1] + s * x + c * y)
                   for x, y in ((-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy))]
        return Polygon(corners, closed=True, **style)
    r = getattr(o, "radius_m", None)
    if r is None:
        size = np.asarray(getattr(o, "size_m", (1.0, 1.0, 1.0)), dtype=float)
        r = 0.5 * max(size[0], size[1])
    return Circle((centre[0], centre[1]), float(r), **style)


def _draw_obstacles(ax: Axes, world: Any, t_end_ns: int, altitude_m: float | None) -> tuple[bool, bool]:
    """Draw the footprints; returns (any moving obstacle, any obstacle off the flight altitude)."""
    obstacles: Sequence[Any] = list(getattr(world, "obstacles", []) or []) if world is not None else []
    moving = off_level = False
    for o in obstacles:
        p0 = np.asarray(getattr(o, "position_enu_m", getattr(o, "position", (0, 0, 0))), dtype=float)
        half_h = float(getattr(o, "height_m", math.inf)) / 2
        off = altitude_m is not None and not (p0[2] - half_h <= altitude_m <= p0[2] + half_h)
        off_level |= off
        style: dict[str, Any] = {"facecolor": C_OBST, "edgecolor": "#24292f", "linewidth": 0.6,
                                 "alpha": 0.8, "zorder": 2}
        if off:
            style.update(alpha=0.3, hatch="///", zorder=1)
        if getattr(o, "motion", None) is not None and hasattr(o, "position_at"):
            moving = True
            ts = np.linspace(0, max(t_end_ns, 1), 80).astype(np.int64)
            track = np.array([np.asarray(o.position_at(int(t)), dtype=float) for t in ts])
            ax.plot(track[:, 0], track[:, 1], ":", color=C_OBST, lw=1.2, zorder=2)
            style.update(facecolor="none", linestyle="--")
        ax.add_patch(_obstacle_patch(o, p0, **style))
    return moving, off_level


def trajectory_limits(
    world: Any, points: Sequence[np.ndarray], margin_m: float = 1.0
) -> tuple[float, float, float, float] | None:
    """(xmin, xmax, ymin, ymax): the world rectangle grown to hold every point (the whole path,
    also where it left the field), plus ``margin_m``; None with neither."""
    b = world_bounds(world)
    xs = [float(v) for p in points if len(p) for v in np.asarray(p, dtype=float)[:, 0] if math.isfinite(v)]
    ys = [float(v) for p in points if len(p) for v in np.asarray(p, dtype=float)[:, 1] if math.isfinite(v)]
    if b is None and not xs:
        return None
    lo_x = min([*xs, *([b[0]] if b else [])]) - margin_m
    hi_x = max([*xs, *([b[1]] if b else [])]) + margin_m
    lo_y = min([*ys, *([b[2]] if b else [])]) - margin_m
    hi_y = max([*ys, *([b[3]] if b else [])]) + margin_m
    return lo_x, hi_x, lo_y, hi_y


#: Where the trajectory's axes sit in its figure (fractions), so the HTML page can put a marker
#: on the PNG at a vehicle position.
TRAJECTORY_AXES = (0.09, 0.08, 0.62, 0.86)  # left, bottom, width, height


@dataclass(frozen=True)
class MapLimits:
    """The drawn limits of the trajectory's axes (ENU m), after equal scaling."""

    xmin: float
    xmax: float
    ymin: float
    ymax: float


def _estimate_enu(record: FlightRecord, world: Any) -> np.ndarray:
    """The estimate in the world: the autopilot's local frame placed at its recorded origin,
    else at the start (where the autopilot initialises in our runs)."""
    origin = record.est_origin_enu
    if origin is None:
        origin = world_start_goal(world, record.summary)[0]
    return record.est_position_enu(origin if origin is not None else np.zeros(3))


def _map_points(record: FlightRecord, world: Any) -> list[np.ndarray]:
    """Everything the map must show (ENU x, y): truth, estimate, start and goal, collisions."""
    pts: list[np.ndarray] = [record.truth_position_enu[:, :2]] if len(record.truth_position_enu) else []
    if len(record.est_position_ned):
        pts.append(_estimate_enu(record, world)[:, :2])
    sg = [v for v in world_start_goal(world, record.summary) if v is not None]
    if sg:
        pts.append(np.array([v[:2] for v in sg]))
    if record.collisions:
        pts.append(np.array([c.position_enu[:2] for c in record.collisions]))
    return pts


def _map_figure(lim: tuple[float, float, float, float] | None) -> tuple[Figure, Axes]:
    """An 11 in wide figure whose axes (at TRAJECTORY_AXES) have about the map's aspect."""
    width_in, (ax_w, ax_h) = 11.0, TRAJECTORY_AXES[2:]
    height_in = 7.0
    if lim is not None:
        aspect = (lim[3] - lim[2]) / max(lim[1] - lim[0], 1e-6)
        height_in = min(max(width_in * ax_w * aspect / ax_h, 4.0), 10.0)
    fig = Figure(figsize=(width_in, height_in))
    return fig, fig.add_axes(TRAJECTORY_AXES)


def _draw_world(ax: Axes, record: FlightRecord, world: Any) -> list[Any]:
    """Obstacles, with their legend entries."""
    p = record.truth_position_enu
    altitude = getattr(world, "flight_altitude_m", None) if world is not None else None
    if altitude is None and len(p):
        altitude = float(np.median(p[:, 2]))
    moving, off_level = _draw_obstacles(ax, world, record.t_ns[-1] if len(record.t_ns) else 0, altitude)
    handles: list[Any] = []
    if world is not None and list(getattr(world, "obstacles", []) or []):
        handles.append(Patch(facecolor=C_OBST, edgecolor="#24292f", alpha=0.8, label="obstacle"))
    if off_level:
        handles.append(Patch(facecolor=C_OBST, edgecolor="#24292f", alpha=0.3, hatch="///",
                             label=f"obstacle above/below {altitude:.1f} m"))
    if moving:
        handles.append(Line2D([], [], ls=":", color=C_OBST, label="moving obstacle (t=0, path)"))
    return handles


def _draw_flight(ax: Axes, record: FlightRecord, world: Any) -> list[Any]:
    """Truth and estimate, start, goal and collisions, with their legend entries."""
    handles: list[Any] = []
    p = record.truth_position_enu
    if len(p):
        ax.plot(p[:, 0], p[:, 1], "-", color=C_TRUTH, lw=2.0, zorder=4)
        handles.append(Line2D([], [], color=C_TRUTH, lw=2.0, label="trajectory (truth)"))
        e = _estimate_enu(record, world)
        ax.plot(e[:, 0], e[:, 1], "--", color=C_EST, lw=1.2, zorder=5)
        handles.append(Line2D([], [], color=C_EST, ls="--", lw=1.2, label="estimate (autopilot)"))
    start, goal = world_start_goal(world, record.summary)
    if start is not None:
        ax.plot(start[0], start[1], "o", ms=10, mfc="white", mec="black", mew=2, zorder=6)
        handles.append(Line2D([], [], marker="o", ls="", ms=9, mfc="white", mec="black", mew=2, label="start"))
    if goal is not None:
        ax.plot(goal[0], goal[1], "*", ms=18, color="#bf8700", mec="black", zorder=6)
        r = float(record.summary.get("goal_radius_m") or 0.0)
        if r > 0:
            ax.add_patch(Circle((goal[0], goal[1]), r, fill=False, ec="#bf8700", ls="--", zorder=6))
        handles.append(Line2D([], [], marker="*", ls="", ms=14, color="#bf8700", mec="black", label="goal"))
    if record.collisions:
        c = np.array([col.position_enu for col in record.collisions])
        ax.plot(c[:, 0], c[:, 1], "X", ms=12, color=C_COLL, mec="black", zorder=7)
        handles.append(Line2D([], [], marker="X", ls="", ms=11, color=C_COLL, mec="black",
                              label=f"collision ({len(record.collisions)})"))
    return handles


def trajectory_map(record: FlightRecord, world: Any, path: Path) -> MapLimits:
    """Top-down trajectory (ENU metres): truth, estimate, obstacles, start/goal, collisions;
    returns the axes' final limits.

    The map always holds the whole path (see :func:`trajectory_limits`); the legend sits
    outside it, on the right. The axes are placed at :data:`TRAJECTORY_AXES` with equal
    scale on x and y (the limits are widened on one axis to keep it)."""
    lim = trajectory_limits(world, _map_points(record, world))
    fig, ax = _map_figure(lim)
    handles = _draw_world(ax, record, world) + _draw_flight(ax, record, world)
    if lim is not None:
        ax.set_xlim(lim[0], lim[1])
        ax.set_ylim(lim[2], lim[3])
    # equal scale: the box is fixed, so matplotlib widens one axis' limits (never clips)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east x [m]")
    ax.set_ylabel("north y [m]")
    summary = record.summary
    title = "Top-down trajectory"
    if summary.get("scenario"):
        title += f" — {summary['scenario']}" + (f" (seed {summary['seed']})" if "seed" in summary else "")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    left, bottom, ax_w, ax_h = TRAJECTORY_AXES
    fig.legend(handles=handles, loc="upper left", bbox_to_anchor=(left + ax_w + 0.02, bottom + ax_h),
               fontsize=8, framealpha=0.9, borderaxespad=0.0)
    _save(fig, path)
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    return MapLimits(float(x0), float(x1), float(y0), float(y1))


def plot_trajectory(record: FlightRecord, world: Any, path: Path) -> Path:
    """Top-down trajectory (ENU metres): truth, estimate, obstacles, start/goal, collisions."""
    trajectory_map(record, world, path)
    return path


def _seconds(t_ns: np.ndarray) -> np.ndarray:
    return np.asarray(t_ns, dtype=np.int64) / 1e9


def _no_data(ax: Axes, what: str) -> None:
    ax.text(0.5, 0.5, f"no {what} recorded", ha="center", va="center", transform=ax.transAxes,
            color="#57606a")


def plot_velocity_heading(record: FlightRecord, path: Path) -> Path:
    """v_d and psi_t over time (Fig. 13b), with the vehicle's true speed and heading."""
    fig = Figure(figsize=(8.0, 5.5), layout="constrained")
    ax_v, ax_h = fig.subplots(2, 1, sharex=True)
    vd = record.value("v_d")
    t = _seconds(record.t_ns)
    speed = np.linalg.norm(record.truth_velocity_enu[:, :2], axis=1) if len(t) else np.zeros(0)
    if len(vd.t_ns):
        ax_v.step(_seconds(vd.t_ns), vd.value, where="post", color=C_CMD, lw=1.5, label="$v_d$ (stack)")
    if len(t):
        ax_v.plot(t, speed, color=C_TRUTH, lw=1.0, alpha=0.8, label="horizontal speed (truth)")
    if not len(vd.t_ns) and not len(t):
        _no_data(ax_v, "velocity")
    ax_v.set_ylabel("velocity [m/s]")
    ax_v.set_title("Desired velocity $v_d$ and heading angle $\\psi_t$")
    ax_v.grid(True, alpha=0.3)
    if ax_v.get_legend_handles_labels()[0]:
        ax_v.legend(loc="best", fontsize=8)

    psi = record.value("psi_t")
    if len(psi.t_ns):
        # psi_t is a NED heading (from north, clockwise): plotted in degrees, unwrapped.
        ax_h.plot(_seconds(psi.t_ns), np.degrees(np.unwrap(psi.value)), color=C_CMD, lw=1.5,
                  label="$\\psi_t$ (stack, NED)")
    if len(t):
        yaw_enu = np.array([matrix_to_euler_rpy(quat_xyzw_to_matrix(q))[2] for q in record.truth_quat_xyzw])
        yaw_ned = np.array([wrap_pi(math.pi / 2 - y) for y in yaw_enu])
        ax_h.plot(t, np.degrees(np.unwrap(yaw_ned)), color=C_TRUTH, lw=1.0, alpha=0.8,
                  label="heading (truth, NED)")
    if not len(psi.t_ns) and not len(t):
        _no_data(ax_h, "heading")
    ax_h.set_ylabel("heading [deg]")
    ax_h.set_xlabel("sim time [s]")
    ax_h.grid(True, alpha=0.3)
    if ax_h.get_legend_handles_labels()[0]:
        ax_h.legend(loc="best", fontsize=8)
    return _save(fig, path)


def plot_collision_probability(record: FlightRecord, path: Path) -> Path:
    """p_coll with the velocity command (Fig. 12b): over time, and v_d against p_coll."""
    fig = Figure(figsize=(10.0, 4.2), layout="constrained")
    ax_t, ax_s = fig.subplots(1, 2, width_ratios=[1.6, 1.0])
    pc, vd = record.value("p_coll"), record.value("v_d")
    if len(pc.t_ns):
        ax_t.plot(_seconds(pc.t_ns), pc.value, color=C_COLL, lw=1.4, label="$p_{coll}$")
    else:
        _no_data(ax_t, "p_coll")
    ax_t.set_ylim(-0.02, 1.02)
    ax_t.set_xlabel("sim time [s]")
    ax_t.set_ylabel("collision probability $p_{coll}$")
    ax_t.grid(True, alpha=0.3)
    ax_t.set_title("Collision probability and velocity command")
    ax2 = ax_t.twinx()
    if len(vd.t_ns):
        ax2.step(_seconds(vd.t_ns), vd.value, where="post", color=C_CMD, lw=1.2, label="$v_d$")
    ax2.set_ylabel("$v_d$ [m/s]", color=C_CMD)
    h1, l1 = ax_t.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    if h1 or h2:
        ax_t.legend(h1 + h2, l1 + l2, loc="upper right", fontsize=8)
    # v_d against p_coll: the two are sent for the same frame (same capture time).
    common, ia, ib = np.intersect1d(pc.t_ns, vd.t_ns, return_indices=True)
    if len(common):
        sc = ax_s.scatter(pc.value[ia], vd.value[ib], c=_seconds(common), s=10, cmap="viridis")
        fig.colorbar(sc, ax=ax_s, label="sim time [s]")
    else:
        _no_data(ax_s, "p_coll / v_d pairs")
    ax_s.set_xlim(-0.02, 1.02)
    ax_s.set_xlabel("$p_{coll}$")
    ax_s.set_ylabel("$v_d$ [m/s]")
    ax_s.grid(True, alpha=0.3)
    ax_s.set_title("$v_d$ against $p_{coll}$")
    return _save(fig, path)


def plot_clearance(record: FlightRecord, path: Path, min_clearance_m: float | None = None) -> Path:
    """Minimum clearance to any obstacle and altitude over time, with events and collisions."""
    fig = Figure(figsize=(8.0, 4.5), layout="constrained")
    ax_c, ax_z = fig.subplots(2, 1, sharex=True)
    t = _seconds(record.t_ns)
    if len(t):
        ax_c.plot(t, record.min_clearance_m, color=C_TRUTH, lw=1.2, label="minimum clearance")
        ax_z.plot(t, record.truth_position_enu[:, 2], color=C_TRUTH, lw=1.2, label="altitude (truth)")
        origin = record.est_origin_enu
        z0 = 0.0 if origin is None else float(origin[2])
        ax_z.plot(t, z0 - record.est_position_ned[:, 2], "--", color=C_EST, lw=1.0,
                  label="altitude (estimate)" + ("" if origin is not None else ", local"))
    else:
        _no_data(ax_c, "clearance")
    if min_clearance_m is not None:
        ax_c.axhline(min_clearance_m, color="#bf8700", ls="--", lw=1.0, label="required")
    ax_c.axhline(0.0, color=C_COLL, lw=0.8)
    for col in record.collisions:
        ax_c.axvline(col.t_ns / 1e9, color=C_COLL, lw=0.8, alpha=0.6)
    for ev in record.events:
        ax_z.axvline(ev.t_ns / 1e9, color="#57606a", lw=0.6, ls=":", alpha=0.7)
    ax_c.set_ylabel("clearance [m]")
    ax_c.set_title("Clearance and altitude (dotted lines: events, red: collisions)")
    ax_z.set_ylabel("altitude [m]")
    ax_z.set_xlabel("sim time [s]")
    for a in (ax_c, ax_z):
        a.grid(True, alpha=0.3)
        if a.get_legend_handles_labels()[0]:
            a.legend(loc="best", fontsize=8)
    return _save(fig, path)


__all__ = [
    "plot_clearance",
    "plot_collision_probability",
    "plot_trajectory",
    "plot_velocity_heading",
    "world_bounds",
    "world_start_goal",
]
