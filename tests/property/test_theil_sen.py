"""The stack's Theil-Sen line (avoidance.refine.theil_sen_line) is scipy's, bit for bit: the
stack does not import scipy (a second of start-up), the filter must not change with it."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import theilslopes

from avoidance.refine import theil_sen_line


@settings(max_examples=200, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(2, 120),
    ties=st.booleans(),
)
def test_theil_sen_is_scipys(seed, n, ties):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.2, 12.0, n)
    if ties:  # repeated x (superpixels of one depth) and repeated y
        x = np.round(x, 0)
    y = 1.7 * x + 0.6 + rng.normal(0.0, 0.5, n)
    s, t = theil_sen_line(x, y)
    if np.all(x == x[0]):
        assert math.isnan(s) and math.isnan(t)
        return
    ref = theilslopes(y, x)
    assert s == ref.slope and t == ref.intercept


def test_the_slope_holds_through_outliers():
    x = np.linspace(1.0, 10.0, 30)
    y = 2.0 * x - 1.0
    y[::7] += 25.0  # a fifth are junk
    s, t = theil_sen_line(x, y)
    assert abs(s - 2.0) < 1e-9
    # scipy's "separate" intercept: median(y) - s median(x), which the junk shifts a little
    assert abs(t - (np.median(y) - 2.0 * np.median(x))) < 1e-9 and abs(t + 1.0) < 2.0
