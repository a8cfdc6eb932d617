"""Stray-datagram fuzz: ``python -m hil.autopilot.fuzzbench [--datagrams N] [--ports K]``.

A client (the latched partner) listens while K other sockets, each on its own port, send N
datagrams in all: random bytes, MAVLink 2 frames with a random payload and a broken CRC,
torn packets, and valid packets of every message of the dialect addressed to another
system.  Afterwards the partner, the heartbeat, the mode, the arming state and the
parameters must be what they were (PX4: the partner is fixed once,
mavlink_receiver.cpp ``set_client_source_initialized``; alien targets change nothing).
"""

from __future__ import annotations

import argparse
import socket
import time
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

BATCH = 64  # datagrams sent between two service calls (well under the socket buffer)


@dataclass
class FuzzResult:
    datagrams: int
    ports: int
    partner_kept: bool
    state_kept: bool
    heartbeats: int
    sim_s: float
    cpu_s: float


def _valid_packets(rng: np.random.Generator) -> list[bytes]:
    """One packet of each dialect message with random field values, for another system (42)."""
    out = []
    mav = mavlink.MAVLink(None, srcSystem=200, srcComponent=1)
    for cls in sorted(mavlink.mavlink_map.values(), key=lambda c: c.msgname):
        lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
        args: list[object] = []
        for name, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
            n = lengths[name]
            if name == "target_system":
                args.append(42)
                continue
            if ftype == "char":
                args.append(bytes(rng.integers(32, 127, max(n, 1)).astype(np.uint8)))
                continue
            if ftype in ("float", "double"):
                v: object = np.asarray(rng.normal(0.0, 1e3, size=n)).tolist() if n else float(rng.normal(0.0, 1e3))
            else:
                bits = int(ftype.split("int")[1].split("_")[0])
                lo, hi = (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1) if not ftype.startswith("u") else (0, 2**bits - 1)
                hi = min(hi, 2**31 - 1)
                lo = max(lo, -(2**31))
                v = rng.integers(lo, hi, size=n).tolist() if n else int(rng.integers(lo, hi))
            args.append(v)
        try:
            out.append(bytes(cls(*args).pack(mav)))
        except Exception:  # a field the packer refuses (e.g. an enum range): skip that message
            continue
    return out


def run_fuzz(datagrams: int, ports: int = 4, seed: int = 0) -> FuzzResult:
    from hil.autopilot import Autopilot, AutopilotConfig, LinkConfig
    from hil.autopilot.testing import LockstepClient
    from vehicle.sim import SimConfig, Simulation
    from vehicle.worlds import generate_world

    rng = np.random.default_rng(seed)
    sim = Simulation(SimConfig(), generate_world("open"), seed=seed)
    ap = Autopilot(sim, AutopilotConfig(links=[LinkConfig(name="offboard", local_port=0, remote_port=9)]), seed=seed)
    client = LockstepClient(ap)
    strays = []
    for _ in range(ports):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        strays.append(s)
    dest = ("127.0.0.1", ap.links["offboard"].local_port)
    try:
        client.send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
        client.step(250)
        partner = ap.links["offboard"].remote
        before = (ap.armed, ap.mode, dict(ap.params))
        valid = _valid_packets(rng)
        client.received.clear()
        t0_ns = ap.time_ns
        c0 = time.process_time()
        sent = 0
        while sent < datagrams:
            for _ in range(min(BATCH, datagrams - sent)):
                kind = int(rng.integers(0, 4))
                if kind == 0:
                    data = bytes(rng.integers(0, 256, int(rng.integers(1, 300))).astype(np.uint8))
                elif kind == 1:  # a MAVLink 2 frame, random payload, CRC wrong (almost surely)
                    n = int(rng.integers(0, 255))
                    body = bytes(rng.integers(0, 256, n + 9).astype(np.uint8))
                    data = bytes([0xFD, n]) + body[1:]
                else:
                    pkt = valid[int(rng.integers(0, len(valid)))]
                    data = pkt if kind == 2 else pkt[: int(rng.integers(1, len(pkt)))]
                strays[int(rng.integers(0, ports))].sendto(data, dest)
                sent += 1
            client.step()
        client.step(250)
        cpu = time.process_time() - c0
        hb = sum(1 for m in client.received if m.get_type() == "HEARTBEAT")
        sim_s = (ap.time_ns - t0_ns) / 1e9
        return FuzzResult(
            datagrams=sent, ports=ports, partner_kept=ap.links["offboard"].remote == partner,
            state_kept=(ap.armed, ap.mode, dict(ap.params)) == before, heartbeats=hb, sim_s=sim_s, cpu_s=cpu,
        )
    finally:
        for s in strays:
            s.close()
        client.close()
        ap.close()
        sim.close()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--datagrams", type=int, default=100_000)
    p.add_argument("--ports", type=int, default=4)
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    r = run_fuzz(a.datagrams, a.ports, a.seed)
    ok = r.partner_kept and r.state_kept and r.heartbeats >= int(r.sim_s) - 1
    print(f"{r.datagrams} datagrams from {r.ports} ports over {r.sim_s:.1f} s sim ({r.cpu_s:.1f} s CPU): "
          f"partner kept {r.partner_kept}, state kept {r.state_kept}, heartbeats {r.heartbeats} "
          f"-> {'OK' if ok else 'FAIL'}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
