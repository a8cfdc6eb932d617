"""Stand-in flights for tests/unit/hil/campaign/test_campaign_signals.py (not the product).

Run as a script it is a campaign to interrupt: ``hil campaign`` (hil.cli.main, exit code and
message included) with ``fly_fn=slow_fly``. Field 0 flies at once (kinematic.py); every other
flight writes its worker's pid, starts a stand-in stack (a ManagedProcess, in a session of its
own like the real stack), writes that one's pid and sleeps far longer than the test waits.
"""

from __future__ import annotations

import functools
import os
import sys
import time
from pathlib import Path
from typing import Any

from kinematic import kinematic_fly

from hil.process import ManagedProcess

STACK_SLEEP_S = 120.0


def slow_fly(sc: Any, opt: Any) -> Any:
    out = Path(opt.out_dir)
    (out / "worker.pid").write_text(f"{os.getpid()}\n")
    if out.name == "0000":
        return kinematic_fly(sc, opt)
    stack = ManagedProcess([sys.executable, "-c", f"import time; time.sleep({STACK_SLEEP_S})"], out / "stack.log")
    stack.start()
    try:
        (out / "stack.pid").write_text(f"{stack.pid}\n")
        time.sleep(STACK_SLEEP_S)
    finally:  # as the runner's teardown: a flight that ends stops its stack
        stack.stop(timeout_s=1.0)
    raise AssertionError("slow_fly is there to be interrupted")


def main(argv: list[str]) -> int:
    import hil.campaign.campaign as campaign
    from hil.cli import main as hil_main

    # hil campaign imports run_campaign from here when it runs
    campaign.run_campaign = functools.partial(campaign.run_campaign, fly_fn=slow_fly)  # type: ignore[assignment]
    return hil_main(["campaign", *argv])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
