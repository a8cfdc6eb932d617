"""Fly a scripted trajectory through the default forest and write one picture.

``python -m vehicle.demo --out DIR [--seed N] [--world NAME]``

Kinematic playback (no autopilot): a collision-free path from the world's planner, smoothed,
flown at constant speed and altitude with the nose along the path. Writes ``DIR/demo.png``:
top-down map with the path and both camera views (RGB and z-depth) at the middle of the flight.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pybullet as p  # noqa: E402
from matplotlib.patches import Circle, Polygon  # noqa: E402
from numpy.typing import NDArray  # noqa: E402
from scipy.ndimage import uniform_filter1d  # noqa: E402

from vehicle.errors import VehicleError  # noqa: E402
from vehicle.rig import RigConfig, StereoFrame  # noqa: E402
from vehicle.sim import SimConfig, Simulation  # noqa: E402
from vehicle.worlds import DEFAULT_WORLD, World, generate_world  # noqa: E402

SPEED_MPS = 2.0
CLEARANCE_M = 0.9


def scripted_path(world: World, clearance_m: float = CLEARANCE_M) -> NDArray[np.float64]:
    """A smoothed collision-free path (N×2, ~0.1 m spacing) from start to goal."""
    path = world.free_path(clearance_m)
    if path is None:
        raise VehicleError(f"world {world.name!r} has no path with clearance {clearance_m} m")
    smooth = uniform_filter1d(path, size=min(25, len(path)), axis=0, mode="nearest")
    smooth[0], smooth[-1] = path[0], path[-1]
    return smooth


def draw_map(ax: plt.Axes, world: World, path: NDArray[np.float64], marker: NDArray[np.float64] | None) -> None:
    for o in world.obstacles:
        c = o.position_enu_m
        if o.kind == "box":
            hx, hy = o.size_m[0] / 2, o.size_m[1] / 2
            cs, sn = math.cos(o.yaw_rad), math.sin(o.yaw_rad)
            corners = [(c[0] + cs * x - sn * y, c[1] + sn * x + cs * y) for x, y in ((-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy))]
            ax.add_patch(Polygon(corners, closed=True, color="#7a6a5a" if o.role != "beam" else "#b05030"))
        else:
            ax.add_patch(Circle((c[0], c[1]), o.radius_m, color="#4a3020" if o.motion is None else "#3050c0"))
    ax.plot(path[:, 0], path[:, 1], "-", color="#20a040", lw=2, label="path")
    ax.plot(*world.start_enu_m[:2], "o", color="k", label="start")
    ax.plot(*world.goal_enu_m[:2], "*", color="r", ms=14, label="goal")
    if marker is not None:
        ax.plot(marker[0], marker[1], "D", color="orange", label="camera views")
    (x0, y0), (x1, y1) = world.bounds_min_enu_m, world.bounds_max_enu_m
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.legend(loc="lower right", fontsize=7)


def run(out: Path, seed: int = 0, world_name: str = DEFAULT_WORLD) -> Path:
    world = generate_world(world_name, seed=seed)
    path = scripted_path(world)
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    cfg = SimConfig(rig=RigConfig(resolution="320x240"))
    alt = world.flight_altitude_m
    min_clear = math.inf
    frame: StereoFrame | None = None
    mid = s[-1] / 2
    with Simulation(cfg, world, seed=seed) as sim:
        dt = 0.1
        for t in np.arange(0.0, s[-1] / SPEED_MPS, dt):
            d = t * SPEED_MPS
            xy = np.array([np.interp(d, s, path[:, 0]), np.interp(d, s, path[:, 1])])
            ahead = np.array([np.interp(d + 0.5, s, path[:, 0]), np.interp(d + 0.5, s, path[:, 1])])
            yaw = math.atan2(ahead[1] - xy[1], ahead[0] - xy[0])
            sim.reset_pose([xy[0], xy[1], alt], p.getQuaternionFromEuler([0.0, 0.0, yaw]))
            min_clear = min(min_clear, sim.min_clearance_m())
            if frame is None and d >= mid:
                frame = sim.rig.render(sim)
                marker = xy
        assert frame is not None
    fig = plt.figure(figsize=(14, 7))
    gs = fig.add_gridspec(2, 3, width_ratios=[1.3, 1, 1])
    draw_map(fig.add_subplot(gs[:, 0]), world, path, marker)
    far = cfg.rig.resolve()[0].far_m
    for col, (name, img) in enumerate((("left", frame.left), ("right", frame.right))):
        ax = fig.add_subplot(gs[0, col + 1])
        ax.imshow(img.rgb)
        ax.set_title(f"{name} camera (RGB)")
        ax.axis("off")
        ax = fig.add_subplot(gs[1, col + 1])
        im = ax.imshow(np.minimum(img.depth, 20.0), cmap="viridis_r")
        ax.set_title(f"{name} z-depth (m, clipped at 20; sky = {far:.0f})")
        ax.axis("off")
        fig.colorbar(im, ax=ax, fraction=0.035)
    fig.suptitle(f"{world.name} seed {seed}: {len(world.obstacles)} obstacles, path {s[-1]:.1f} m, "
                 f"min clearance {min_clear:.2f} m")
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    png = out / "demo.png"
    fig.savefig(png, dpi=90)
    plt.close(fig)
    return png


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m vehicle.demo", description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="output directory")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--world", default=DEFAULT_WORLD, help="world preset name")
    args = ap.parse_args(argv)
    try:
        png = run(args.out, args.seed, args.world)
    except VehicleError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    print(png)
    return 0


if __name__ == "__main__":
    sys.exit(main())
