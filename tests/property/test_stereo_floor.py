"""The stereo floor of the corridor law (avoidance.pipeline.stereo_floor): stereo can only
lower the refined depth, only where it is dense, and only under its range."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from avoidance.pipeline import stereo_floor


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    valid_share=st.floats(0.0, 1.0),
    max_m=st.floats(0.5, 8.0),
    window=st.sampled_from([3, 5]),
)
def test_stereo_never_raises_depth_and_holes_never_pull_it_near(seed, valid_share, max_m, window):
    rng = np.random.default_rng(seed)
    refined = rng.uniform(0.2, 12.0, (24, 32)).astype(np.float32)
    stereo = rng.uniform(0.1, 15.0, (24, 32)).astype(np.float32)
    stereo[rng.random((24, 32)) > valid_share] = np.nan
    out = stereo_floor(refined, stereo, max_m, window, 0.6)
    assert out.shape == refined.shape and out.dtype == np.float32
    assert np.all(out <= refined)
    lowered = out < refined
    # what it lowered to is under the range and was measured (never a hole's stand-in value)
    assert np.all(out[lowered] < max_m)
    assert np.all(np.isfinite(stereo[lowered]))
    no_stereo = np.full_like(stereo, np.nan)
    assert np.array_equal(stereo_floor(refined, no_stereo, max_m, window, 0.6), refined)


def test_a_lone_match_is_ignored_and_a_surface_wins():
    refined = np.full((40, 40), 6.0, np.float32)
    stereo = np.full((40, 40), np.nan, np.float32)
    stereo[5, 5] = 1.0  # one stray match: SGBM noise
    stereo[20:30, 20:30] = 2.0  # a wall 2 m away the network read at 6 m
    out = stereo_floor(refined, stereo, 4.0, 5, 0.6)
    assert out[5, 5] == 6.0
    assert np.all(out[22:28, 22:28] == 2.0)
    # beyond its range stereo does not count, however dense
    assert np.all(stereo_floor(refined, stereo, 1.5, 5, 0.6) == refined)


def _pipeline():
    from avoidance.calibration import RigCalibration
    from avoidance.config import load_config
    from avoidance.mono import OracleDepthEstimator
    from avoidance.pipeline import AvoidancePipeline

    cfg = load_config()
    return AvoidancePipeline(RigCalibration.symmetric(160, 120), cfg, OracleDepthEstimator(cfg.mono.oracle, seed=0))


@settings(max_examples=40, deadline=None)
@given(
    n0=st.floats(-20, 20), e0=st.floats(-20, 20), yaw0=st.floats(-3.1, 3.1),
    fwd=st.floats(0.5, 4.0), right=st.floats(-2.0, 2.0),
    step=st.floats(0.0, 0.4), turn=st.floats(-0.3, 0.3),
)
def test_a_stereo_point_counts_once_the_next_frame_sees_it_at_the_same_place(n0, e0, yaw0, fwd, right, step, turn):
    import math

    p = _pipeline()
    first = p._confirmed_stereo(np.array([[fwd, right]]), n0, e0, yaw0)
    assert len(first) == 0  # seen once: not yet
    # the vehicle moved and turned; the same world point, in the new body frame
    n1, e1, yaw1 = n0 + step * math.cos(yaw0), e0 + step * math.sin(yaw0), yaw0 + turn
    c0, s0 = math.cos(yaw0), math.sin(yaw0)
    pn, pe = n0 + fwd * c0 - right * s0, e0 + fwd * s0 + right * c0
    c1, s1 = math.cos(yaw1), math.sin(yaw1)
    f1, r1 = (pn - n1) * c1 + (pe - e1) * s1, -(pn - n1) * s1 + (pe - e1) * c1
    again = p._confirmed_stereo(np.array([[f1, r1], [f1 + 2.0, r1 + 2.0]]), n1, e1, yaw1)
    # the same place is confirmed; a match 2.8 m away from anything seen before is not
    assert again.shape == (1, 2) and np.allclose(again[0], [f1, r1])
