"""``hil fly --render``: which flights render in a second process (hil/flight_job.py)."""

from __future__ import annotations

import pytest

from hil import flight_job
from hil.flight_job import parallel_render_wanted
from hil.scenario import load_scenario


def test_auto_renders_in_a_worker_from_320x240_on_two_cores(monkeypatch: pytest.MonkeyPatch) -> None:
    small, large = load_scenario("forest_25x25"), load_scenario("forest_25x25_320")
    assert (small.rig.width, large.rig.width) == (160, 320)
    monkeypatch.setattr(flight_job.os, "cpu_count", lambda: 2)
    assert parallel_render_wanted("auto", large) is True
    assert parallel_render_wanted("auto", small) is False
    monkeypatch.setattr(flight_job.os, "cpu_count", lambda: 1)
    assert parallel_render_wanted("auto", large) is False
    assert parallel_render_wanted("parallel", small) is True
    assert parallel_render_wanted("serial", large) is False


def test_unknown_render_mode_is_refused() -> None:
    with pytest.raises(ValueError, match="render must be auto, serial or parallel"):
        parallel_render_wanted("threads", load_scenario("forest_25x25"))
