from __future__ import annotations

import argparse
import time
from pathlib import Path

from hil.autopilot import serve
from hil.autopilot.tlog import read_tlog


def test_serve_runs_paced_and_writes_tlog(tmp_path: Path) -> None:
    p = argparse.ArgumentParser()
    serve.add_arguments(p)
    tlog = tmp_path / "serve.tlog"
    args = p.parse_args(["--duration-s", "2", "--speed", "20", "--offboard-local-port", "0",
                         "--gcs-local-port", "0", "--tlog", str(tlog), "--quiet"])
    t0 = time.monotonic()
    assert serve.run(args) == 0
    wall = time.monotonic() - t0
    assert wall >= 2 / 20 * 0.9  # paced: not faster than the speed factor allows
    recs = list(read_tlog(tlog))
    assert recs and recs[-1][0] <= 2_000_000 + 10_000
    bad = p.parse_args(["--speed", "0", "--quiet"])
    assert serve.run(bad) == 2
