"""Comparing the setpoints of a replay with those a flight recorded (for ``hil replay``).

Setpoints are matched on the capture time of the frame they answer (``capture_ns``), the one
quantity both runs share; when a frame got several setpoints the last one counts. Velocity
components that either side leaves NaN (ignored by its type_mask) are not compared; yaw is
compared on the circle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hil.record.record import CommandTrack


@dataclass(frozen=True)
class CommandComparison:
    matched: int  # frames both runs answered
    missing: int  # frames the recording answered and the replay did not
    extra: int  # frames the replay answered and the recording did not
    max_velocity_diff_mps: float  # largest |Δv| (Euclidean over compared components), 0 if none
    rms_velocity_diff_mps: float
    max_yaw_diff_rad: float  # largest wrapped |Δyaw| where both set a yaw, 0 if none

    def within(self, velocity_tol_mps: float, yaw_tol_rad: float = math.inf) -> bool:
        """Every recorded frame was answered again, and within the tolerances."""
        return (
            self.missing == 0
            and self.max_velocity_diff_mps <= velocity_tol_mps
            and self.max_yaw_diff_rad <= yaw_tol_rad
        )

    def describe(self) -> str:
        return (
            f"{self.matched} setpoints compared ({self.missing} missing, {self.extra} extra): "
            f"velocity difference max {self.max_velocity_diff_mps:.3f} m/s, "
            f"rms {self.rms_velocity_diff_mps:.3f} m/s; yaw difference max "
            f"{math.degrees(self.max_yaw_diff_rad):.2f} deg"
        )


def _last_per_capture(c: CommandTrack) -> dict[int, int]:
    order = np.argsort(c.t_applied_ns, kind="stable")
    return {int(c.capture_ns[i]): int(i) for i in order}


def compare_commands(recorded: CommandTrack, replayed: CommandTrack) -> CommandComparison:
    """How far the replayed setpoints are from the recorded ones, frame by frame."""
    a, b = _last_per_capture(recorded), _last_per_capture(replayed)
    common = sorted(a.keys() & b.keys())
    dv: list[float] = []
    dyaw: list[float] = []
    for cap in common:
        va, vb = recorded.velocity_ned[a[cap]], replayed.velocity_ned[b[cap]]
        ok = np.isfinite(va) & np.isfinite(vb)
        dv.append(float(np.linalg.norm((va - vb)[ok])))
        ya, yb = float(recorded.yaw_rad[a[cap]]), float(replayed.yaw_rad[b[cap]])
        if math.isfinite(ya) and math.isfinite(yb):
            dyaw.append(abs((ya - yb + math.pi) % (2 * math.pi) - math.pi))
    return CommandComparison(
        matched=len(common),
        missing=len(a.keys() - b.keys()),
        extra=len(b.keys() - a.keys()),
        max_velocity_diff_mps=max(dv, default=0.0),
        rms_velocity_diff_mps=float(np.sqrt(np.mean(np.square(dv)))) if dv else 0.0,
        max_yaw_diff_rad=max(dyaw, default=0.0),
    )
