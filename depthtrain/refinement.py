"""The stack's depth refinement (avoidance.pipeline) applied to stored test pairs.

Evaluation "with refinement" runs exactly what flies: ``AvoidancePipeline.perceive`` with the
calibration of the rig the pair was rendered with (vehicle/'s calibration file of that rig, read
by the stack's loader: depthtrain.evaluate.refiner_rig), StereoSGBM on the overlap strip, SLICO superpixels, reliable points, the 50 % rule and the OLS
fit of eq. 3. The mono depth is the network's (computed once, handed in through a
pass-through estimator). Each pair gets a fresh (s, t) state (Table II is per image, not a
flight): the first accepted update initialises the filter, so the result is that pair's own
fit; when the update is skipped (too few reliable points) the mono depth is used unchanged.
``refine.start_from_initial`` is switched off here: in flight it makes the filter start at the
initial scale and move toward each frame's fit with the time constant, so one frame alone
would never move it; the frame's fit (bounds and gates included) is what a table of single
frames can measure.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

from avoidance.calibration import RigCalibration
from avoidance.config import StackConfig
from avoidance.pipeline import AvoidancePipeline
from avoidance.refine import ScaleOffsetFilter, ols_fit

F32 = NDArray[np.float32]


class _Given:
    """MonoDepthEstimator that returns precomputed depth images."""

    name = "given"

    def __init__(self) -> None:
        self.mono: dict[int, F32] = {}

    def estimate(
        self, rgb: Mapping[int, np.ndarray], depth: Mapping[int, np.ndarray] | None
    ) -> dict[int, np.ndarray]:
        return {c: self.mono[c] for c in rgb}


class StackRefiner:
    """Refine a pair's mono depth with the stack's own refinement (one rig calibration)."""

    def __init__(self, calib: RigCalibration, cfg: StackConfig) -> None:
        self.cfg = cfg
        self._refine = cfg.refine.model_copy(update={"start_from_initial": False})
        self._given = _Given()
        self.pipeline = AvoidancePipeline(calib, self.cfg, self._given)
        self.n_updated = 0
        self.n_skipped = 0

    def refine_pair(
        self, rgb: tuple[NDArray[np.uint8], NDArray[np.uint8]], mono: tuple[F32, F32]
    ) -> tuple[F32, F32]:
        self._given.mono = {0: mono[0], 1: mono[1]}
        self.pipeline.filter = ScaleOffsetFilter(self._refine)
        per = self.pipeline.perceive({0: rgb[0], 1: rgb[1]}, None, 0)
        if per.update is not None and per.update.updated:
            self.n_updated += 1
        else:
            self.n_skipped += 1
        return per.refined_m[0], per.refined_m[1]

    def refine_pair_ideal(
        self, gt: tuple[F32, F32], mono: tuple[F32, F32], seed: int, n_points: int = 200,
        noise_rel: float = 0.03, max_depth_m: float = 30.0,
    ) -> tuple[F32, F32]:
        """Upper bound of the refinement: OLS d = s d^ + t on ``n_points`` ground-truth points
        (3 % noise) drawn from the stereo overlap of both cameras, as if stereo were perfect.
        Tells apart errors of the stereo points from errors of the mono depth's shape."""
        h, w = gt[0].shape
        masks = self.pipeline._geometry(w, h).stereo.overlap_mask
        rng = np.random.default_rng(seed)
        xs, ys = [], []
        for c in (0, 1):
            ok = masks[c] & (gt[c] > 0) & (gt[c] < max_depth_m) & np.isfinite(mono[c])
            idx = np.flatnonzero(ok)
            if idx.size:
                pick = rng.choice(idx, size=min(n_points // 2, idx.size), replace=False)
                xs.append(mono[c].ravel()[pick].astype(np.float64))
                ys.append(gt[c].ravel()[pick] * (1 + noise_rel * rng.standard_normal(pick.size)))
        fit = ols_fit(np.concatenate(xs), np.concatenate(ys)) if xs else None
        if fit is None:
            return mono
        s, t = fit
        return ((s * mono[0] + t).astype(np.float32), (s * mono[1] + t).astype(np.float32))
