"""Path checks of the campaign table: leaving the world rectangle and the path ratio."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from hil.checks import left_field, path_ratio


def _record(xy: list[tuple[float, float]]) -> SimpleNamespace:
    pos = np.array([[x, y, 1.5] for x, y in xy], dtype=float)
    return SimpleNamespace(
        t_ns=np.arange(len(xy), dtype=np.int64) * 100_000_000,
        truth_position_enu=pos,
        summary={"start_enu": [-10.5, 0.0, 0.0], "goal_enu": [10.5, 0.0, 0.0]},
    )


def test_a_path_inside_the_field_did_not_leave_it() -> None:
    rec = _record([(-10.5, 0.0), (0.0, 12.0), (10.5, 0.0)])
    assert not left_field(rec, (25.0, 25.0))


def test_a_path_around_the_forest_left_it() -> None:
    rec = _record([(-10.5, 0.0), (-10.5, 13.0), (10.5, 13.0), (10.5, 0.0)])
    assert left_field(rec, (25.0, 25.0))
    assert not left_field(rec, (25.0, 27.0))  # a wider field holds it


def test_path_ratio_is_length_over_straight_distance() -> None:
    assert path_ratio(_record([(-10.5, 0.0), (10.5, 0.0)])) == pytest.approx(1.0)
    detour = _record([(-10.5, 0.0), (0.0, 10.5), (10.5, 0.0)])
    assert path_ratio(detour) == pytest.approx(2 * np.hypot(10.5, 10.5) / 21.0)


def test_path_ratio_undefined_without_a_trajectory() -> None:
    assert path_ratio(_record([(-10.5, 0.0)])) is None
    assert not left_field(_record([]), (25.0, 25.0))
