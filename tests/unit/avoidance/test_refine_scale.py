"""The scale-only refinement (refine.model: scale) and pixel points (refine.points: pixels)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from avoidance.config import RefineConfig, load_config
from avoidance.errors import ConfigError
from avoidance.refine import ScaleOffsetFilter, reliable_points

SCALE = RefineConfig(model="scale", points="pixels", min_points=20, max_depth_m=4.0)
FAST = settings(max_examples=60, deadline=None)
floats_any = st.floats(allow_nan=True, allow_infinity=True, width=64)


def test_the_code_defaults_are_the_paper_s_fit_on_superpixels() -> None:
    # the code keeps eq. (3) on reliable superpixels; default.yaml chooses what flies
    assert RefineConfig().model == "affine" and RefineConfig().points == "superpixels"
    assert load_config().refine.points != "pixels" or load_config().refine.model == "scale"


def test_pixel_points_need_the_scale_model(tmp_path: object) -> None:
    with pytest.raises(ValueError, match="needs model: scale"):
        RefineConfig(points="pixels")
    from pathlib import Path

    p = Path(str(tmp_path)) / "c.yaml"
    p.write_text("refine: {points: pixels}\n")
    with pytest.raises(ConfigError, match="refine"):
        load_config(p)


@FAST
@given(st.lists(st.tuples(floats_any, floats_any), max_size=80), st.integers(0, 10**12))
def test_scale_filter_stays_finite_and_bounded_for_any_input(pts: list[tuple[float, float]], t_ns: int) -> None:
    f = ScaleOffsetFilter(SCALE.model_copy(update={"min_points": 3}))
    for k in range(3):
        f.update(np.array([p[0] for p in pts]), np.array([p[1] for p in pts]), t_ns + k * 100_000_000)
        assert math.isfinite(f.scale) and SCALE.scale_bounds[0] <= f.scale <= SCALE.scale_bounds[1]
        assert f.offset_m == SCALE.initial_offset_m


@FAST
@given(st.floats(0.3, 3.0), st.integers(0, 2**31), st.floats(0.0, 0.3))
def test_scale_is_recovered_under_noise_and_outliers(s: float, seed: int, outlier_frac: float) -> None:
    rng = np.random.default_rng(seed)
    f = ScaleOffsetFilter(SCALE)
    for k in range(10):
        truth = rng.uniform(0.8, 3.8, 300)
        x = truth / s
        y = truth * (1 + 0.05 * rng.standard_normal(truth.size))
        bad = rng.random(truth.size) < outlier_frac
        y[bad] = rng.uniform(0.3, 8.0, int(bad.sum()))
        r = f.update(x, y, k * 100_000_000)
        assert r.updated, r.reason
    assert f.scale == pytest.approx(s, rel=0.06)
    assert f.offset_m == 0.0


@FAST
@given(st.integers(0, 19), st.integers(0, 2**31))
def test_scale_update_holds_exactly_below_the_threshold(n: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    f = ScaleOffsetFilter(SCALE)
    x = rng.uniform(1, 3, 100)
    assert f.update(x, 2 * x, 0).updated
    before = (f.scale, f.offset_m)
    x = rng.uniform(1, 2, n)
    r = f.update(x, 0.5 * x, 100_000_000)
    assert not r.updated and (f.scale, f.offset_m) == before


def test_far_points_are_dropped_on_the_mono_side() -> None:
    # near points say s = 2; far ones (2 x mono beyond 4 m) read too near, as far stereo does
    near = np.linspace(0.5, 1.8, 60)
    far = np.linspace(3.0, 6.0, 60)
    x = np.concatenate([near, far])
    y = np.concatenate([2 * near, np.full(far.size, 5.5)])
    f = ScaleOffsetFilter(SCALE)
    assert f.update(x, y, 0).updated
    assert f.scale == pytest.approx(2.0, rel=1e-6)


def test_pixel_points_are_the_stereo_pixels() -> None:
    mono = np.full((6, 8), 2.0, np.float32)
    mono[0, 0] = np.nan
    stereo = np.full((6, 8), np.nan, np.float32)
    stereo[:3] = 3.0
    stereo[1, 1] = 30.0  # far stereo is kept: the filter cuts far points on the mono side
    stereo[2, 2] = 0.0
    labels = np.zeros((3, 4), np.int32)
    x, y = reliable_points(labels, 1, mono, stereo, SCALE)
    assert x.size == 3 * 8 - 2 and np.all(x == 2.0)
    assert sorted(set(y.tolist())) == [3.0, 30.0]


GUARDED = SCALE.model_copy(update={"scale_bounds": (0.4, 2.5), "start_from_initial": True})


def _sky_mismatch_frame() -> tuple[np.ndarray, np.ndarray]:
    # low_texture_walls seed 0 at t = 6.4 s (scale fit of 815b7c7): 92 overlap pixels whose
    # mono depth is far (sky, a bare wall) and whose stereo match sits at the largest
    # disparity (about 0.25 m): log(stereo / mono) = -4.6, tightly clustered
    rng = np.random.default_rng(7)
    x = rng.uniform(22.0, 30.0, 92)
    return x, x * np.exp(rng.uniform(-4.84, -4.11, x.size))


def test_a_consistent_mismatch_of_far_pixels_collapses_the_unguarded_scale() -> None:
    # the failure the guard is for: with bounds [1e-3, 1e3] and the first fit replacing the
    # state, one such frame sets s to about 0.01 (every depth 1 % of the network's: blocked)
    f = ScaleOffsetFilter(SCALE.model_copy(update={"max_depth_m": 4.0}))
    x, y = _sky_mismatch_frame()
    assert f.update(x, y, 0).updated
    assert f.scale < 0.05


def test_the_guarded_scale_ignores_far_pixels_mismatched_near() -> None:
    f = ScaleOffsetFilter(GUARDED)
    x, y = _sky_mismatch_frame()
    for k in range(5):
        r = f.update(x, y, k * 100_000_000)
        assert not r.updated, r.reason
    assert f.scale == 1.0


def test_the_guarded_filter_starts_at_the_initial_scale() -> None:
    # the first accepted fit moves s by one frame's share of the time constant, not all of it
    f = ScaleOffsetFilter(GUARDED)
    x = np.linspace(0.5, 1.8, 100)
    assert f.update(x, 2.0 * x, 0).updated and f.scale == 1.0  # no elapsed time yet
    assert f.update(x, 2.0 * x, 100_000_000).updated
    a = 1.0 - math.exp(-0.1 / GUARDED.time_constant_s)
    assert f.scale == pytest.approx(1.0 + a * (2.0 - 1.0), rel=1e-9)
    for k in range(2, 80):
        f.update(x, 2.0 * x, k * 100_000_000)
    assert f.scale == pytest.approx(2.0, rel=0.02)


@FAST
@given(st.floats(0.001, 1000.0), st.integers(0, 2**31))
def test_the_guarded_scale_never_leaves_its_bounds(s: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    f = ScaleOffsetFilter(GUARDED)
    for k in range(10):
        x = rng.uniform(0.2, 30.0, 200)
        f.update(x, s * x * np.exp(0.05 * rng.standard_normal(x.size)), k * 100_000_000)
        assert GUARDED.scale_bounds[0] <= f.scale <= GUARDED.scale_bounds[1]
