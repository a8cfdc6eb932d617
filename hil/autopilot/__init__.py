"""PX4-SITL-like autopilot emulator: MAVLink endpoint, commander, EKF, PX4-style cascade.

    from hil.autopilot import Autopilot, AutopilotConfig, LinkConfig
    ap = Autopilot(sim, AutopilotConfig(...), seed=0)
    ap.step(); msgs = ap.service_links(["offboard"]); ap.close()

See docs/autopilot.md for the PX4 behaviours reproduced and those that are not.
"""

from hil.autopilot.autopilot import Autopilot
from hil.autopilot.config import AutopilotConfig, LinkConfig
from hil.autopilot.errors import (
    AutopilotConfigError,
    AutopilotError,
    LinkError,
    ParamError,
    TlogError,
)
from hil.autopilot.simulator import SimulatorLike

__all__ = [
    "Autopilot",
    "AutopilotConfig",
    "AutopilotConfigError",
    "AutopilotError",
    "LinkConfig",
    "LinkError",
    "ParamError",
    "SimulatorLike",
    "TlogError",
]
