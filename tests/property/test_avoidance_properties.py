"""Property tests of the stack: regression filter, skip rule, command
smoothing, mirror symmetry, monotonicity."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from avoidance.command import HeadingController, SuperpixelSet, fuse, image_command, wrap_pi
from avoidance.config import AvoidConfig, RefineConfig, load_config
from avoidance.refine import ScaleOffsetFilter

pytestmark = pytest.mark.property
FAST = settings(max_examples=60, deadline=None)
CFG = RefineConfig()
AV = AvoidConfig()
# the class defaults, the shipped (tuned) config, and every optional knob on
AVS = [AV, load_config().avoid, AvoidConfig(blocked_p_coll=0.5, weight_fov_scale=0.5, steer_mass_gain=4.0, g_c=6.0)]

floats_any = st.floats(allow_nan=True, allow_infinity=True, width=64)


@FAST
@given(st.lists(st.tuples(floats_any, floats_any), max_size=60), st.integers(0, 10**12))
def test_filter_stays_finite_and_bounded_for_any_input(pts: list[tuple[float, float]], t_ns: int) -> None:
    f = ScaleOffsetFilter(CFG)
    for k in range(3):
        x = np.array([p[0] for p in pts], dtype=float)
        y = np.array([p[1] for p in pts], dtype=float)
        f.update(x, y, t_ns + k * 100_000_000)
        assert math.isfinite(f.scale) and math.isfinite(f.offset_m)
        assert CFG.scale_bounds[0] <= f.scale <= CFG.scale_bounds[1]
        assert CFG.offset_bounds_m[0] <= f.offset_m <= CFG.offset_bounds_m[1]


@FAST
@given(
    st.floats(0.3, 5.0), st.floats(-2.0, 2.0), st.integers(0, 2**31), st.floats(0.0, 0.3)
)
# found by hypothesis: the preliminary Theil-Sen line let outliers into the last frame's fit
# (s off by 7-9 %, Theil-Sen breaks down near 29 % outliers); fixed by starting from the
# points that agree with the filter's current s, t and re-selecting with the OLS fit (avoidance/refine.py)
@example(s=0.4375, t=-1.75, seed=100, outlier_frac=0.298828125)
@example(s=0.5, t=-1.75, seed=200, outlier_frac=0.298828125)
def test_filter_converges_under_noise_and_outliers(s: float, t: float, seed: int, outlier_frac: float) -> None:
    rng = np.random.default_rng(seed)
    f = ScaleOffsetFilter(CFG)
    for k in range(30):
        x = rng.uniform(0.5, 8.0, 120)
        y = s * x + t
        y = y * (1 + 0.01 * rng.standard_normal(x.size))
        out = rng.random(x.size) < outlier_frac
        y[out] = y[out] * rng.choice([0.2, 3.0], int(out.sum()))
        ok = y > 0
        f.update(x[ok], y[ok], k * 100_000_000)
    assert f.scale == pytest.approx(s, rel=0.05, abs=0.02)
    assert f.offset_m == pytest.approx(t, abs=0.1 + 0.05 * abs(s) * 8)


@FAST
@given(st.integers(0, CFG.min_points - 1), st.integers(0, 2**31))
def test_update_skip_holds_exactly_below_threshold(n: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    f = ScaleOffsetFilter(CFG)
    x = rng.uniform(1, 5, 40)
    f.update(x, 1.3 * x + 0.2, 0)
    before = (f.scale, f.offset_m)
    x2 = rng.uniform(1, 5, n)
    r = f.update(x2, 9.0 * x2 + 4.0, 100_000_000)
    assert not r.updated and (f.scale, f.offset_m) == before
    # degenerate denominator (all mono equal) also holds exactly
    r = f.update(np.full(50, 2.0), rng.uniform(1, 9, 50), 200_000_000)
    assert not r.updated and (f.scale, f.offset_m) == before


@FAST
@given(
    st.lists(st.tuples(st.floats(-1, 1), st.floats(0, 1), st.floats(-math.pi, math.pi)), min_size=1, max_size=30),
    st.floats(-math.pi, math.pi),
    st.tuples(st.floats(-50, 50), st.floats(-50, 50)),
    st.sampled_from(AVS),
)
def test_heading_smoothing_bounded_wrap_safe_and_ranges(
    steps: list[tuple[float, float, float]], yaw0: float, goal: tuple[float, float], av: AvoidConfig
) -> None:
    hc = HeadingController(av)
    yaw = yaw0
    for k, (delta, p, _) in enumerate(steps):
        prev = hc.psi_prev if hc.psi_prev is not None else wrap_pi(yaw)
        sp = hc.step(delta, 0.0, p, (0.0, 0.0, -2.5), yaw, goal, k * 100_000_000)
        step = abs(wrap_pi(sp.yaw_rad - prev))
        if not sp.at_goal:
            assert step <= 0.3 * abs(wrap_pi(hc.last_target - prev)) + 1e-9
        assert -math.pi <= sp.yaw_rad < math.pi
        assert 0.0 <= sp.p_coll <= 1.0 and 0.0 <= sp.v_d_mps <= av.v_max_mps
        yaw = sp.yaw_rad


def test_no_jump_across_pi() -> None:
    hc = HeadingController(AV)
    hc.psi_prev = math.pi - 0.05
    sp = hc.step(0.0, 0.0, 0.0, (0.0, 0.0, -2.5), math.pi - 0.05, (-10.0, -0.5), 0)  # goal just past -pi
    assert abs(wrap_pi(sp.yaw_rad - (math.pi - 0.05))) < 0.1


sp_strategy = st.lists(
    st.tuples(st.floats(0.2, 40.0), st.floats(1.0, 500.0), st.floats(-1.2, 1.2), st.floats(-0.8, 0.8)),
    min_size=1,
    max_size=40,
)


def _set(items: list[tuple[float, float, float, float]]) -> SuperpixelSet:
    a = np.array(items, dtype=float)
    return SuperpixelSet(a[:, 0], a[:, 1], a[:, 2], a[:, 3], int(a[:, 1].sum()))


@FAST
@given(sp_strategy, sp_strategy, st.sampled_from(AVS))
def test_mirror_symmetry(
    left: list[tuple[float, float, float, float]], right: list[tuple[float, float, float, float]], av: AvoidConfig
) -> None:
    sl, sr = _set(left), _set(right)
    cmd = {0: image_command(sl, av, 1.43, 1.1), 1: image_command(sr, av, 1.43, 1.1)}
    # mirrored scene: the right camera sees the mirrored left image and vice versa
    mir = {0: image_command(sr.mirrored(), av, 1.43, 1.1), 1: image_command(sl.mirrored(), av, 1.43, 1.1)}
    d, dv, p = fuse(cmd)
    md, mdv, mp = fuse(mir)
    assert md == pytest.approx(-d, abs=1e-9)
    assert mdv == pytest.approx(dv, abs=1e-9) and mp == pytest.approx(p, abs=1e-9)
    assert -1 <= d <= 1 and 0 <= p <= 1


@FAST
@given(sp_strategy, st.integers(0, 39), st.floats(0.0, 1.0), st.sampled_from(AVS))
def test_nearer_obstacle_never_lowers_p_coll(
    items: list[tuple[float, float, float, float]], idx: int, frac: float, av: AvoidConfig
) -> None:
    base = _set(items)
    i = idx % len(items)
    nearer = list(items)
    d, n, u, v = nearer[i]
    nearer[i] = (d * frac, n, u, v)
    p0 = image_command(base, av, 1.43, 1.1).p_coll
    p1 = image_command(_set(nearer), av, 1.43, 1.1).p_coll
    assert p1 >= p0 - 1e-12
    assert 0.0 <= p1 <= 1.0
