"""CPU cost of the autopilot: ``python -m hil.autopilot.bench [--seconds N]``.

Arms on the ground, takes off and hovers; reports CPU time per simulated second for the
autopilot + physics, and for the physics alone (process CPU time, not wall time, so the
figure does not depend on how loaded the machine is).
"""

from __future__ import annotations

import argparse
import math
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
    hz = 1e9 / sim.physics_dt_ns
    for _ in range(int(2 * hz)):
        ap.step()
    ap.commander.arm(ap.time_ns, ap.health)
    ap.commander.takeoff(ap.time_ns, ap.health, math.nan)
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
