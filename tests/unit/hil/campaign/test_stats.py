from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.campaign.stats import Rate, wilson_interval, z_for


def test_known_values() -> None:
    # zero collisions in 200 flights: the 95 % upper bound is z²/(n+z²) = 1.88 %
    lo, hi = wilson_interval(0, 200)
    assert lo == 0.0
    z = z_for(0.95)
    assert hi == pytest.approx(z * z / (200 + z * z), rel=1e-12)
    assert hi == pytest.approx(0.01884, abs=1e-5)
    # 10 of 100 (textbook value 0.0552 .. 0.1744)
    lo, hi = wilson_interval(10, 100)
    assert lo == pytest.approx(0.0552, abs=1e-4)
    assert hi == pytest.approx(0.1744, abs=1e-4)
    assert wilson_interval(5, 5)[1] == 1.0


def test_empty_and_invalid() -> None:
    assert wilson_interval(0, 0) == (0.0, 1.0)
    with pytest.raises(ValueError, match="0 <= k <= n"):
        wilson_interval(3, 2)
    with pytest.raises(ValueError, match="confidence"):
        wilson_interval(1, 2, confidence=1.5)
    assert math.isnan(Rate.of(0, 0).value)


@settings(max_examples=60, deadline=None)
@given(n=st.integers(1, 5000), data=st.data())
def test_interval_contains_estimate_and_is_monotone(n: int, data: st.DataObject) -> None:
    k = data.draw(st.integers(0, n))
    lo, hi = wilson_interval(k, n)
    assert 0.0 <= lo <= k / n <= hi <= 1.0
    if k < n:
        lo2, hi2 = wilson_interval(k + 1, n)
        assert lo2 >= lo and hi2 >= hi
    # a wider confidence gives a wider interval
    lo9, hi9 = wilson_interval(k, n, 0.99)
    assert lo9 <= lo + 1e-15 and hi9 >= hi - 1e-15


def test_rate_format_and_dict() -> None:
    r = Rate.of(2, 200)
    d = r.as_dict()
    assert d["k"] == 2 and d["n"] == 200 and d["rate"] == 0.01
    assert d["ci_lo"] < 0.01 < d["ci_hi"] < 0.05
    assert r.format().startswith("1.0 % [")
