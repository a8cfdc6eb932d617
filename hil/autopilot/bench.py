"""CPU cost of the autopilot: ``python -m hil.autopilot.bench [--seconds N]``.

Arms on the ground, takes off and hovers; reports CPU time per simulated second for the
autopilot + physics, and for the physics alone (process CPU time, not wall time, so the
figure does not depend on how loaded the machine is).
"""

from __future__ import annotations

import argparse
import time


def main(argv: list[str] | None = None) -> int:
    from hil.autopilot import Autopilot, AutopilotConfig, LinkConfig
    from vehicle.sim import SimConfig, Simulation
    from vehicle.worlds import generate_world

    ap_ = argparse.ArgumentParser(description=__doc__)
    ap_.add_argument("--seconds", type=float, default=10.0)
    args = ap_.parse_args(argv)
    sim = Simulation(SimConfig(), generate_world("open"), seed=1)
    ap = Autopilot(sim, AutopilotConfig(links=[LinkConfig(name="offboard", local_port=0, remote_port=9)]), seed=1)
    # A client speaks first (MAVLink 2), as any real one does: the link then streams in MAVLink 2.
    import socket

    from pymavlink.dialects.v20 import common as mavlink

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        hb = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
        s.sendto(bytes(hb.pack(mavlink.MAVLink(None, 255, 190))), ("127.0.0.1", ap.links["offboard"].local_port))
        ap.service_links()
    hz = 1e9 / sim.physics_dt_ns
    for _ in range(int(2 * hz)):
        ap.step()
    ap.commander.arm(ap.time_ns, ap.health)
    ap.commander.takeoff(ap.time_ns, ap.health, None)
    n = int(args.seconds * hz)
    c0 = time.process_time()
    for _ in range(n):
        ap.step()
    c1 = time.process_time()
    sim.step(n)
    c2 = time.process_time()
    per_s = (c1 - c0) / args.seconds
    phys = (c2 - c1) / args.seconds
    print(f"autopilot + physics: {per_s * 1e3:.1f} ms CPU per sim second ({1 / per_s:.1f}x real time); "
          f"physics alone {phys * 1e3:.1f} ms; mode {ap.mode}, armed {ap.armed}")
    ap.close()
    sim.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
