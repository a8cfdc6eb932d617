"""summarize / format_summary on hand-made records with known answers."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.record.record import FlightRecord, RecordBuilder
from hil.report import format_summary, path_length_m, summarize


def make_record(positions: list[list[float]], *, lat: list[float] = (), summary: dict[str, Any] | None = None,
                frames: list[list[str]] = (), collide: bool = False, dt_ns: int = 1_000_000_000) -> FlightRecord:
    b = RecordBuilder()
    for k, p in enumerate(positions):
        b.add({"k": "state", "t": k * dt_ns, "tp": p, "tv": [0, 0, 0], "tq": [0, 0, 0, 1],
               "ep": [p[1], p[0], -p[2]], "ev": [0, 0, 0], "ey": 0.0, "c": 3.0 - k})
    for i, v in enumerate(lat):
        b.add({"k": "value", "t": i, "name": "lat_ms", "value": v})
    for i, imgs in enumerate(frames):
        b.add({"k": "frames", "t": i, "seq": i, "images": imgs})
    if collide:
        b.add({"k": "collision", "t": 0, "p": [0, 0, 0], "other": "tree"})
    b.add({"k": "summary", "summary": summary or {}})
    return b.build(source="test", complete=True)


def test_path_length_of_known_polyline() -> None:
    r = make_record([[0, 0, 0], [3, 0, 0], [3, 4, 0], [3, 4, 2]])
    assert summarize(r)["path_length_m"] == pytest.approx(9.0)
    assert path_length_m(np.zeros((1, 3))) == 0.0


def test_latency_percentiles_of_known_values() -> None:
    r = make_record([[0, 0, 0]], lat=[float(v) for v in range(1, 101)])
    s = summarize(r)
    assert s["stack_latency_p50_ms"] == pytest.approx(50.5)
    assert s["stack_latency_p95_ms"] == pytest.approx(95.05)
    assert summarize(make_record([[0, 0, 0]]))["stack_latency_p50_ms"] is None


def test_goal_time_clearance_and_success() -> None:
    pos = [[float(x), 0.0, 2.0] for x in range(6)]  # 1 m/s east
    s = summarize(make_record(pos, summary={"goal_enu": [4.5, 0.2, 2.0], "goal_radius_m": 1.0}))
    assert s["goal_reached"] and s["time_to_goal_s"] == pytest.approx(4.0)  # first within 1 m: x = 4
    assert s["min_clearance_m"] == pytest.approx(-2.0)
    assert s["success"] and not s["collision"]
    s = summarize(make_record(pos, summary={"goal_enu": [4.5, 0.2, 2.0]}, collide=True))
    assert s["collision"] and s["collisions"] == 1 and not s["success"]
    s = summarize(make_record(pos, summary={"goal_enu": [40.0, 0.0, 2.0]}))
    assert not s["goal_reached"] and s["time_to_goal_s"] is None and not s["success"]


def test_frames_dropped_and_real_time_factor() -> None:
    frames = [["left_rgb", "right_rgb"], ["left_rgb"], [], ["left_rgb", "right_rgb"]]
    r = make_record([[0, 0, 0]] * 11, frames=frames, summary={"wall_time_s": 2.5})
    s = summarize(r)
    assert s["frames_dropped"] == 2 and s["frames_sent"] == 4
    assert s["sim_time_s"] == pytest.approx(10.0) and s["real_time_factor"] == pytest.approx(4.0)
    # the runner's own numbers win where it has them; other keys pass through
    s = summarize(make_record([[0, 0, 0]] * 3, frames=frames,
                              summary={"frames_dropped": 7, "real_time_factor": 3.0, "scenario": "x"}))
    assert s["frames_dropped"] == 7 and s["real_time_factor"] == 3.0 and s["scenario"] == "x"


def test_format_summary_has_every_field() -> None:
    r = make_record([[0, 0, 0], [3, 4, 0]], lat=[10.0, 20.0], collide=True,
                    summary={"scenario": "forest25", "seed": 2, "passed": False,
                             "failures": ["collision with tree at t=0.00 s"], "real_time_factor": 3.5})
    text = format_summary(summarize(r))
    for label in ("success", "collision", "minimum clearance", "time to goal", "path length",
                  "stack latency p50", "stack latency p95", "frames dropped", "real-time factor"):
        assert label in text
    assert "forest25 (seed 2) — FAIL" in text and "5.00 m" in text and "3.50×" in text
    assert "collision with tree" in text and "\x1b[" not in text
    assert len(text.splitlines()) <= 24  # one screen


@settings(max_examples=30, deadline=None)
@given(st.lists(st.lists(st.floats(-1e3, 1e3), min_size=3, max_size=3), min_size=2, max_size=30))
def test_property_path_length_bounds(points: list[list[float]]) -> None:
    p = np.asarray(points)
    length = path_length_m(p)
    assert length >= float(np.linalg.norm(p[-1] - p[0])) - 1e-9  # never shorter than the chord
    assert length == pytest.approx(path_length_m(p[::-1]))  # direction does not matter
