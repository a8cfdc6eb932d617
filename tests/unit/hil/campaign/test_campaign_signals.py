"""A local campaign stopped by a signal takes its workers and their stacks down with it, exits
non-zero with one line saying so, and leaves the flights that had finished on disk.

The campaign runs in a subprocess (signal_flights.py: ``hil campaign`` on two spawn workers,
with stand-in flights that start a stand-in stack and sleep); each flight writes the pids of
its worker and its stack, which must all be gone a few seconds after the signal."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

HERE = Path(__file__).parent
#: field 0 finishes at once; fields 1 and 2 are in flight on the two workers when the signal comes
FLIGHTS = 3
STARTUP_S = 60.0  # spawn workers import the harness; the machine may be busy
GONE_S = 10.0  # _stop_pool gives the workers 10 s, a stack takes ~1 s to stop
#: the campaign starts as from a terminal, SIGINT at its default whatever this test inherited: a
#: shell without job control starts background jobs with SIGINT ignored, exec keeps that, and the
#: campaign rightly leaves an ignored SIGINT ignored (hil/campaign/execute.py)
AS_FROM_A_TERMINAL = ("import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_DFL); "
                      "os.execv(sys.executable, [sys.executable, *sys.argv[1:]])")

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")


def _gone(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return True
    return state in ("Z", "X")  # a zombie has exited: nothing reaps it once its parent is gone


def _pids(out: Path, name: str) -> set[int]:
    pids = set()
    for f in out.glob(f"flights/*/*/{name}"):
        with contextlib.suppress(ValueError):  # being written
            pids.add(int(f.read_text()))
    return pids


@pytest.mark.parametrize(("sig", "group"), [
    pytest.param(signal.SIGTERM, False, id="SIGTERM"),
    pytest.param(signal.SIGINT, True, id="SIGINT-to-the-group"),  # a Ctrl-C at a terminal
    pytest.param(signal.SIGKILL, False, id="SIGKILL"),  # the workers notice on their own
])
def test_a_signalled_campaign_takes_its_workers_and_stacks_down(tmp_path: Path, sig: signal.Signals,
                                                                group: bool) -> None:
    out = tmp_path / "camp"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (str(HERE), os.environ.get("PYTHONPATH")) if p))
    cmd = [sys.executable, "-c", AS_FROM_A_TERMINAL, str(HERE / "signal_flights.py"), "forest_25x25", "--flights", str(FLIGHTS),
           "--no-baselines", "--workers", "2", "--quiet", "--out", str(out)]
    out.mkdir()
    (out / "campaign.json").write_text("{}\n")  # an earlier run's summary: must not outlive this one
    log = tmp_path / "campaign.log"
    with open(log, "wb") as logf:  # not a pipe: a leftover worker would hold it open
        proc = subprocess.Popen(cmd, env=env, stdout=logf, stderr=subprocess.STDOUT, start_new_session=True)
    workers: set[int] = set()
    stacks: set[int] = set()
    try:
        deadline = time.monotonic() + STARTUP_S
        first = out / "flights" / "avoidance" / "0000" / "outcome.json"
        while not (first.exists() and len(_pids(out, "stack.pid")) == FLIGHTS - 1):
            assert proc.poll() is None, f"the campaign ended early ({proc.returncode}):\n{log.read_text()}"
            assert time.monotonic() < deadline, f"the flights did not start:\n{log.read_text()}"
            time.sleep(0.1)
        workers, stacks = _pids(out, "worker.pid"), _pids(out, "stack.pid")
        assert len(workers) == 2 and proc.pid not in workers

        t_sig = time.monotonic()
        if group:
            os.killpg(proc.pid, sig)
        else:
            os.kill(proc.pid, sig)
        try:
            rc = proc.wait(timeout=GONE_S)
        except subprocess.TimeoutExpired:
            rc = None
        while time.monotonic() - t_sig < GONE_S and not all(_gone(p) for p in workers | stacks):
            time.sleep(0.1)
        left = sorted(p for p in workers | stacks if not _gone(p))
        assert not left, (f"still running {GONE_S:.0f} s after {sig.name}: {left} (workers {sorted(workers)}, "
                          f"stacks {sorted(stacks)}; the campaign's exit code {rc}):\n{log.read_text()}")
        assert rc is not None, f"the campaign still runs {GONE_S:.0f} s after {sig.name}:\n{log.read_text()}"
        text = log.read_text()
        if sig == signal.SIGKILL:
            assert rc == -signal.SIGKILL
        else:
            assert rc == 128 + sig, text
            assert f"hil: campaign interrupted by {sig.name}; 1 of {FLIGHTS} flights finished" in text, text
            assert "Traceback" not in text, text
        # the finished flight is intact; the unfinished ones and the campaign do not look finished
        assert json.loads(first.read_text())["key"] == "avoidance/0000"
        assert sorted(p.parent.name for p in out.glob("flights/*/*/outcome.json")) == ["0000"]
        assert not (out / "campaign.json").exists()
    finally:  # whatever happened: nothing of this test left running
        with contextlib.suppress(OSError):
            os.killpg(proc.pid, signal.SIGKILL)
        for pid in stacks:
            with contextlib.suppress(OSError):
                os.killpg(pid, signal.SIGKILL)
        for pid in workers:
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)
        proc.wait(5.0)
