"""``hil serve``: the simulation and the autopilot alone, paced to the wall clock.

Point QGroundControl (UDP 14550), MAVProxy, MAVSDK (``udp://:14540``) or a pymavlink
script (``udpin:127.0.0.1:14540``) at it, exactly as at a PX4 SITL.  Input is applied as
it arrives (real-time mode, not lockstep); ``--speed`` runs faster or slower than real time.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from hil.autopilot.autopilot import Autopilot
from hil.autopilot.config import AutopilotConfig, LinkConfig
from hil.autopilot.errors import AutopilotError

# Input is read at this sim-time rate (every tick at 250 Hz would cost CPU for nothing).
SERVICE_PERIOD_NS = 4_000_000


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--world", default="open", help="vehicle.worlds preset (default: open field)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--speed", type=float, default=1.0, help="sim seconds per wall second (default 1)")
    parser.add_argument("--duration-s", type=float, default=0.0, help="stop after this much sim time (0: run until Ctrl-C)")
    parser.add_argument("--config", type=Path, default=None, help="AutopilotConfig YAML (params, home, links, signing)")
    parser.add_argument("--vehicle", default=None, help="vehicle preset (fixtures/vehicle) or YAML path")
    parser.add_argument("--offboard-port", type=int, default=None, help="remote port of the offboard link (PX4: 14540)")
    parser.add_argument("--offboard-local-port", type=int, default=None, help="local port of the offboard link (PX4: 14580; 0 = any)")
    parser.add_argument("--gcs-port", type=int, default=None, help="remote port of the GCS link (PX4: 14550)")
    parser.add_argument("--gcs-local-port", type=int, default=None, help="local port of the GCS link (PX4: 18570; 0 = any)")
    parser.add_argument("--tlog", type=Path, default=None, help="write a .tlog of every message sent and received")
    parser.add_argument("--quiet", action="store_true")


def config_from_args(args: argparse.Namespace) -> AutopilotConfig:
    """The AutopilotConfig `hil serve` runs with: --config (or PX4 SITL's defaults) + the port flags."""
    cfg = AutopilotConfig.from_yaml(args.config) if args.config is not None else AutopilotConfig()
    links = []
    for lk in cfg.links:
        upd: dict[str, int] = {}
        if lk.name == "offboard":
            if args.offboard_port is not None:
                upd["remote_port"] = args.offboard_port
            if args.offboard_local_port is not None:
                upd["local_port"] = args.offboard_local_port
        if lk.name == "gcs":
            if args.gcs_port is not None:
                upd["remote_port"] = args.gcs_port
            if args.gcs_local_port is not None:
                upd["local_port"] = args.gcs_local_port
        links.append(LinkConfig.model_validate({**lk.model_dump(), **upd}))
    data = cfg.model_dump()
    data["links"] = [lk.model_dump() for lk in links]
    if args.tlog is not None:
        data["tlog_path"] = args.tlog
    return AutopilotConfig.model_validate(data)


def run(args: argparse.Namespace) -> int:
    from vehicle.sim import SimConfig, Simulation
    from vehicle.worlds import generate_world

    if args.speed <= 0:
        print(f"hil serve: --speed must be > 0, got {args.speed}", file=sys.stderr)
        return 2
    try:
        cfg = config_from_args(args)
    except AutopilotError as exc:
        print(f"hil serve: {exc}", file=sys.stderr)
        return 2
    sim_cfg = SimConfig(quad=args.vehicle) if args.vehicle else SimConfig()
    sim = Simulation(sim_cfg, generate_world(args.world, seed=args.seed), seed=args.seed)
    try:
        ap = Autopilot(sim, cfg, seed=args.seed)
    except AutopilotError as exc:
        sim.close()
        print(f"hil serve: {exc}", file=sys.stderr)
        return 2
    if not args.quiet:
        for name, link in ap.links.items():
            print(f"hil serve: link {name}: udp {link.cfg.local_host}:{link.local_port} -> "
                  f"{link.remote[0]}:{link.remote[1]}", flush=True)
        print(f"hil serve: world {args.world}, seed {args.seed}, speed x{args.speed}; Ctrl-C to stop", flush=True)
    end_ns = int(args.duration_s * 1e9) if args.duration_s > 0 else None
    wall0 = time.monotonic()
    t0 = ap.time_ns
    n_events = 0
    try:
        while end_ns is None or ap.time_ns - t0 < end_ns:
            if ap.time_ns % SERVICE_PERIOD_NS == 0:
                ap.service_links()
            ap.step()
            if not args.quiet and len(ap.events) > n_events:
                for t, text in ap.events[n_events:]:
                    print(f"[{t / 1e9:9.3f}] {text}", flush=True)
                n_events = len(ap.events)
            delay = wall0 + (ap.time_ns - t0) / 1e9 / args.speed - time.monotonic()
            if delay > 0:
                time.sleep(delay)
    except KeyboardInterrupt:
        pass
    finally:
        ap.close()
        sim.close()
    return 0
