"""Evaluation "with refinement" runs the stack's refinement: it undoes an affine distortion."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from avoidance.depthnet.metrics import depth_metrics
from depthtrain.evaluate import evaluate_set, flying_config, refiner_rig
from depthtrain.generate import render_set
from depthtrain.refinement import StackRefiner

# the refine keys flown until the scale fit (815b7c7): eq. (3) on reliable superpixels
AFFINE = ["refine.model=affine", "refine.points=superpixels", "refine.min_points=8", "refine.outlier_rel=0.5",
          "refine.max_depth_m=5.0"]
SCALE = ["refine.model=scale", "refine.points=pixels", "refine.min_points=60", "refine.max_depth_m=4.0",
         "refine.outlier_rel=0.4"]


def test_refinement_recovers_scale_and_offset(tmp_path: Path) -> None:
    # the affine fit (texture mask, 5 m cut, R^2 test) skips most procedural forest pairs
    # (docs/depth.md); this world's two pairs both update
    data = render_set(["forest"], [20_004], 2, 320, 240, seed=0, name="t")
    ref = StackRefiner(refiner_rig("test_seen", 320, 240, tmp_path), flying_config(None, AFFINE))
    gains = []
    for i in (0, 2):
        gt = (data.depth[i], data.depth[i + 1])
        ml, mr = (np.where(g > 0, 0.5 * g + 2.0, 0.0).astype(np.float32) for g in gt)
        mono = (ml, mr)
        rl, _rr = ref.refine_pair((data.rgb[i], data.rgb[i + 1]), mono)
        before = depth_metrics(mono[0], gt[0], max_depth_m=40).abs_rel
        after = depth_metrics(rl, gt[0], max_depth_m=40).abs_rel
        gains.append(after / before)
    assert ref.n_updated == 2
    assert min(gains) < 0.5  # distorted AbsRel ~0.2, refined a few percent


def test_median_baseline_row_is_evaluated(tmp_path: Path) -> None:
    data = render_set(["forest"], [7], 2, 64, 48, seed=0, name="t")
    r = evaluate_set(data, None, refiner_rig("test_seen", 64, 48, tmp_path), refine=True, cfg=flying_config())
    mono = r["mono"]
    assert isinstance(mono, dict) and 0.0 < mono["delta1"] < 1.0
    assert "refined" not in r and r["images"] == 4


def test_the_scale_refinement_recovers_a_scale_where_the_affine_fit_skips(tmp_path: Path) -> None:
    # forest 20_001: the affine fit skips both pairs (too few reliable superpixels), the scale fit
    # (what flies since 815b7c7) updates on the first
    data = render_set(["forest"], [20_001], 2, 160, 120, seed=0, name="t")
    calib = refiner_rig("test_seen", 160, 120, tmp_path)
    affine = StackRefiner(calib, flying_config(None, AFFINE))
    scale = StackRefiner(calib, flying_config(None, SCALE))
    for i in (0, 2):
        gt = (data.depth[i], data.depth[i + 1])
        ml, mr = (np.where(g > 0, g / 1.6, 0.0).astype(np.float32) for g in gt)
        affine.refine_pair((data.rgb[i], data.rgb[i + 1]), (ml, mr))
        before = scale.n_updated
        rl, _rr = scale.refine_pair((data.rgb[i], data.rgb[i + 1]), (ml, mr))
        if scale.n_updated > before:  # 160x120 stereo reads this forest ~10 % far: s = 1.78, not 1.6
            assert 1.6 < scale.pipeline.filter.scale < 1.9
            assert depth_metrics(rl, gt[0], max_depth_m=40).abs_rel < 0.4 * depth_metrics(ml, gt[0], max_depth_m=40).abs_rel
    assert affine.n_updated == 0 and scale.n_updated == 1
