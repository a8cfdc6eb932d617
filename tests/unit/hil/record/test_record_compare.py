"""compare_commands matches setpoints on capture time and measures their differences."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil.record.compare import compare_commands
from hil.record.record import CommandTrack


def track(caps: list[int], v: list[list[float]], yaw: list[float]) -> CommandTrack:
    n = len(caps)
    return CommandTrack(
        t_applied_ns=np.asarray(caps, dtype=np.int64) + 10, capture_ns=np.asarray(caps, dtype=np.int64),
        velocity_ned=np.asarray(v, dtype=float).reshape(-1, 3), yaw_rad=np.asarray(yaw, dtype=float),
        yaw_rate_radps=np.zeros(n), type_mask=np.zeros(n, dtype=np.int64), frame=np.ones(n, dtype=np.int64),
    )


def test_identical_tracks_match_exactly() -> None:
    t = track([0, 100, 200], [[1, 0, 0], [1, 1, 0], [0, 1, 0]], [0.0, 0.5, 1.0])
    c = compare_commands(t, t)
    assert (c.matched, c.missing, c.extra) == (3, 0, 0)
    assert c.max_velocity_diff_mps == 0.0 and c.within(0.0, 0.0)


def test_differences_missing_extra_and_wrap() -> None:
    rec = track([0, 100, 200], [[1, 0, 0], [1, 1, 0], [0, 1, math.nan]], [math.pi - 0.01, 0.5, 1.0])
    rep = track([0, 200, 300], [[1, 0.3, 0.4], [0, 1, 5.0], [9, 9, 9]], [-math.pi + 0.01, math.nan, 0.0])
    c = compare_commands(rec, rep)
    assert (c.matched, c.missing, c.extra) == (2, 1, 1)
    assert c.max_velocity_diff_mps == pytest.approx(0.5)  # frame 0: |(0, .3, .4)|; frame 200: NaN vz skipped
    assert c.rms_velocity_diff_mps == pytest.approx(math.sqrt(0.25 / 2))
    assert c.max_yaw_diff_rad == pytest.approx(0.02)  # across ±pi, not 2pi - 0.02
    assert not c.within(1.0) and "2 setpoints compared" in c.describe()
