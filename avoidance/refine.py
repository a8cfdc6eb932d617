"""Depth refinement (paper §III-B, eqs. 2-3; where the paper is open or wrong, below).

Choices where the paper is open, each tested:

* Regression: correct ordinary least squares of stereo depth ``d`` on mono depth ``d_hat``,
  ``d = s·d_hat + t`` with s the SLOPE and t the INTERCEPT. (The paper's printed s_d is
  the intercept formula: gap 1.)
* Skip rule: the update is skipped — s and t are kept *exactly* — when fewer than
  ``min_points`` reliable points remain, when the denominator ``n·Σx² − (Σx)²`` is
  degenerate (≤ 1e-9·n·Σx², i.e. all x nearly equal), when any sum is not finite, or when
  the fit leaves ``scale_bounds`` / ``offset_bounds_m`` (a non-physical fit). Hence the
  state is always finite and bounded.
* Reliable points (gap 2): one point per superpixel, from pixels with a stereo value; the
  superpixel is kept when at least ``min_coverage`` of its pixels have stereo depth and
  the stereo variation std/mean ≤ ``max_rel_spread``. The point is (mean mono, mean
  stereo) over those pixels (means: O(pixels) with bincount, see the benchmark).
* Far points are dropped on the mono side: a point whose mono depth, mapped by the filter's
  current (s, t) and by this frame's Theil–Sen line, lies beyond ``max_depth_m`` for both. Selecting on the dependent variable (the stereo depth) would flatten the
  slope (s too small, t too large); selecting on the independent one does not bias OLS.
* 50 % rule: a point is an outlier when the mono depth, mapped by a seed line, deviates
  from the stereo depth by more than 50 % of the stereo depth. (Raw mono is only defined up
  to an affine map, so it has to be mapped before it can be compared.) Two seeds are tried,
  the filter's current (s, t) and this frame's Theil–Sen line; Theil–Sen wins when it keeps
  at least 25 % more points than the prior: a wrong prior cannot lock itself in, and
  Theil–Sen's 29 % breakdown point does not bind while the prior is good. The OLS fit then re-selects its inliers.
* Poor fits are skipped too (s, t held exactly): an OLS line whose R² on the inliers is
  below ``min_r2``. At 160x120 the 10 cm baseline measures far things badly (a tree at
  12 m or the white sky comes out at 6-9 m) and the near points often span little depth,
  so a frame's points can be nearly uncorrelated; OLS then returns s → 0, t → mean depth
  (every depth "6 m"), which blinds the avoidance. Such a frame carries no scale
  information, so it must not move the filter.
* ``model: scale`` (a key of its own; the default ``affine`` is eq. 3 as above): d = s·d_hat +
  t with t held at its current value (``initial_offset_m``) and s the exponential of the median
  of log((stereo − t) / mono) over the inliers. Far points are dropped on the mono side as
  above (s·mono + t beyond ``max_depth_m`` for both seeds), the 50 % gate is seeded from the
  prior's s and from this frame's median ratio (the frame's seed wins only with a quarter
  more inliers), then re-selected with the fit itself up to 3 times. There is no R² test: one
  parameter cannot collapse to "every depth the mean" the way the affine fit does. Why: at
  160x120 the near stereo spans too little depth for a slope (most frames fail R² or keep
  fewer than n superpixels), while the ratio of stereo to mono depth is measured well by a
  few hundred pixels; with the network's output already metric, the scale alone carries most
  of the gain (docs/depth.md: an oracle scale-only fit is as good as an oracle affine one).
* ``points: pixels``: every pixel with a stereo value (and finite mono) is a point, without
  the superpixel aggregation; the median is robust to SGBM's single wrong matches, which the
  superpixel spread test exists to remove. Needs ``model: scale`` (Theil-Sen, the affine
  fit's seed, is O(n²) in points); ``min_points`` then counts pixels.
* First-order filter with time constant τ on capture time:
  ``x ← x + (1 − e^(−Δt/τ))·(x_new − x)``; the first accepted update initialises it. Δt is
  the time since the previous FRAME (skipped ones included), so an update after a run of
  skips moves the state by one frame's share, never replaces it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from avoidance.config import RefineConfig
from avoidance.superpixels import group_stats, to_grid

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class UpdateResult:
    scale: float
    offset_m: float
    n_points: int
    n_inliers: int
    updated: bool
    reason: str  # "updated" or why the update was skipped


def ols_fit(x: F64, y: F64, w: F64 | None = None) -> tuple[float, float] | None:
    """(Weighted) least-squares slope and intercept of y on x, None when degenerate or
    non-finite. With weights the sums are weighted sums (n becomes Σw)."""
    if x.size < 2:
        return None
    ww = np.ones_like(x) if w is None else np.asarray(w, dtype=np.float64)
    with np.errstate(all="ignore"):
        n = float(np.sum(ww))
        sx, sy = float(np.sum(ww * x)), float(np.sum(ww * y))
        sxx, sxy = float(np.sum(ww * x * x)), float(np.sum(ww * x * y))
        denom = n * sxx - sx * sx
    if not all(math.isfinite(v) for v in (n, sx, sy, sxx, sxy, denom)) or n <= 0.0:
        return None
    if denom <= 1e-9 * n * sxx or denom <= 0.0:
        return None
    s = (n * sxy - sx * sy) / denom
    t = (sy * sxx - sx * sxy) / denom
    if not (math.isfinite(s) and math.isfinite(t)):
        return None
    return s, t


def _r_squared(x: F64, y: F64) -> float:
    """Coefficient of determination of the OLS line (0 when undefined)."""
    with np.errstate(all="ignore"):
        c = np.corrcoef(x, y)[0, 1]
    return float(c * c) if math.isfinite(float(c)) else 0.0


class ScaleOffsetFilter:
    """State (s, t) of eq. (3) with the update-skip rule and the first-order filter."""

    def __init__(self, cfg: RefineConfig) -> None:
        self.cfg = cfg
        self.scale = float(cfg.initial_scale)
        self.offset_m = float(cfg.initial_offset_m)
        self.initialised = bool(cfg.start_from_initial)
        self._last_ns: int | None = None

    def _weights(self, depth_m: F64) -> F64:
        p = self.cfg.weight_power
        return np.ones_like(depth_m) if p == 0 else np.maximum(depth_m, self.cfg.weight_ref_m) ** (-p)

    def _skip(self, n: int, n_in: int, reason: str) -> UpdateResult:
        return UpdateResult(self.scale, self.offset_m, n, n_in, False, reason)

    def update(self, mono: F64, stereo: F64, time_ns: int) -> UpdateResult:
        x = np.asarray(mono, dtype=np.float64).ravel()
        y = np.asarray(stereo, dtype=np.float64).ravel()
        if x.shape != y.shape:
            raise ValueError(f"mono has {x.size} points, stereo {y.size}")
        with np.errstate(all="ignore"):
            ok = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0) & (np.abs(x) < 1e6) & (np.abs(y) < 1e6)
        x, y = x[ok], y[ok]
        n = int(x.size)
        # the filter's clock is the frame's capture time, skipped frames included: a frame
        # accepted after a run of skips moves the state by one frame's share, not all of it
        prev_ns = self._last_ns
        if self.initialised:
            self._last_ns = time_ns
        if n < self.cfg.min_points:
            return self._skip(n, 0, f"n={n} < threshold {self.cfg.min_points}")
        if self.cfg.model == "scale":
            return self._update_scale(x, y, n, time_ns, prev_ns)
        return self._update_affine(x, y, n, time_ns, prev_ns)

    def _update_affine(self, x: F64, y: F64, n: int, time_ns: int, prev_ns: int | None) -> UpdateResult:
        """``model: affine``: eq. (3) by weighted OLS on the near inliers (module docstring)."""
        if float(np.ptp(x)) <= 1e-9 * float(np.max(np.abs(x))):
            return self._skip(n, 0, "degenerate: mono depths all equal")
        near = self._near_points(x, y)
        if isinstance(near, str):
            return self._skip(n, 0, near)
        x, y = x[near], y[near]
        gate = self._inlier_seed(x, y)
        if gate is None:
            return self._skip(n, 0, "no robust preliminary fit")
        inl, seed = gate
        # stereo depth error grows as d^2 (a disparity error of a fraction of a pixel), so a
        # far point is worth far less than a near one: weights 1/d^p with d the seed line's
        # depth (a function of mono only, so the weights do not select on the stereo value)
        wts = self._weights(seed[0] * x + seed[1])
        n_in = int(inl.sum())
        if n_in < self.cfg.min_points:
            return self._skip(n, n_in, f"inliers n={n_in} < threshold {self.cfg.min_points}")
        fit = ols_fit(x[inl], y[inl], wts[inl])
        if fit is None:
            return self._skip(n, n_in, "degenerate denominator")
        fit, inl = self._reselect(x, y, wts, fit, inl)
        xi, yi, n_in = x[inl], y[inl], int(inl.sum())
        s, t = fit
        r2 = _r_squared(xi, yi)
        if r2 < self.cfg.min_r2:
            return self._skip(n, n_in, f"poor fit: R^2={r2:.2f} < {self.cfg.min_r2}")
        return self._accept(s, t, n, n_in, time_ns, prev_ns)

    def _near_points(self, x: F64, y: F64) -> NDArray[np.bool_] | str:
        """The near points, or why there are too few.

        Far points are selected on the INDEPENDENT variable (mono mapped by the prior, or by a
        robust fit of this frame before the first update). Cutting on the stereo depth itself
        (the dependent variable) flattens the slope: s too small, t too large. Both the prior
        and this frame's line nominate near points, so a wrong prior that maps everything
        beyond max_depth_m cannot starve the filter for ever."""
        ts_all = _theil_sen(x, y)
        if ts_all is None and not self.initialised:
            return "no robust preliminary fit"
        near = np.zeros(x.shape, dtype=bool)
        for line in ([(self.scale, self.offset_m)] if self.initialised else []) + ([ts_all] if ts_all else []):
            near |= line[0] * x + line[1] <= self.cfg.max_depth_m
        if int(near.sum()) < self.cfg.min_points:
            return f"n={int(near.sum())} near points < threshold {self.cfg.min_points}"
        return near

    def _inlier_seed(self, x: F64, y: F64) -> tuple[NDArray[np.bool_], tuple[float, float]] | None:
        """The inlier gate (the paper's 50 % rule) and the line that seeded it.

        Seeded from the prior AND from this frame's Theil-Sen line; Theil-Sen wins only when it
        keeps a quarter more points than the prior, so a wrong prior cannot lock itself in, and
        Theil-Sen's 29 % breakdown point does not bind while the prior is good."""
        ts_near = _theil_sen(x, y)
        g_ts = None if ts_near is None else np.abs(ts_near[0] * x + ts_near[1] - y) <= self.cfg.outlier_rel * y
        inl = g_ts
        if self.initialised:
            g_prior = np.abs(self.scale * x + self.offset_m - y) <= self.cfg.outlier_rel * y
            if g_ts is None or int(g_ts.sum()) < 1.25 * int(g_prior.sum()):
                inl = g_prior
        if inl is None:
            return None
        seed = (self.scale, self.offset_m) if inl is not g_ts or ts_near is None else ts_near
        return inl, (seed if seed[0] > 0 else (1.0, 0.0))

    def _reselect(
        self, x: F64, y: F64, wts: F64, fit: tuple[float, float], inl: NDArray[np.bool_]
    ) -> tuple[tuple[float, float], NDArray[np.bool_]]:
        """Re-select the inliers with the OLS fit itself (up to 3 times): the preliminary
        Theil-Sen line can let a few outliers in where the stereo depth is small; a new
        selection is kept only if enough points remain."""
        for _ in range(3):
            inl2 = np.abs(fit[0] * x + fit[1] - y) <= self.cfg.outlier_rel * y
            if int(inl2.sum()) < self.cfg.min_points or np.array_equal(inl2, inl):
                break
            fit2 = ols_fit(x[inl2], y[inl2], wts[inl2])
            if fit2 is None:
                break
            fit, inl = fit2, inl2
        return fit, inl

    def _accept(self, s: float, t: float, n: int, n_in: int, time_ns: int, prev_ns: int | None) -> UpdateResult:
        """Bounds check, then the first-order filter (the first accepted update initialises)."""
        (smin, smax), (tmin, tmax) = self.cfg.scale_bounds, self.cfg.offset_bounds_m
        if not (smin <= s <= smax and tmin <= t <= tmax):
            return self._skip(n, n_in, f"fit s={s:.3g}, t={t:.3g} outside bounds")
        if not self.initialised or (prev_ns is None and not self.cfg.start_from_initial):
            self.scale, self.offset_m = s, t
            self.initialised = True
        else:
            dt = 0.0 if prev_ns is None else max(0.0, (time_ns - prev_ns) * 1e-9)
            tau = self.cfg.time_constant_s
            a = 1.0 if tau <= 0.0 else 1.0 - math.exp(-dt / tau)
            self.scale += a * (s - self.scale)
            self.offset_m += a * (t - self.offset_m)
        self._last_ns = time_ns
        return UpdateResult(self.scale, self.offset_m, n, n_in, True, "updated")

    def _update_scale(self, x: F64, y: F64, n: int, time_ns: int, prev_ns: int | None) -> UpdateResult:
        """``model: scale``: s from the median log ratio, t held (module docstring)."""
        t = self.offset_m
        with np.errstate(all="ignore"):
            lr = np.log(y - t) - np.log(x)
        ok = np.isfinite(lr)
        if int(ok.sum()) < self.cfg.min_points:
            return self._skip(n, 0, f"n={int(ok.sum())} points above the offset < threshold {self.cfg.min_points}")
        x, y, lr = x[ok], y[ok], lr[ok]

        def select(k: float) -> NDArray[np.bool_]:  # near on the mono side, and inside the 50 % gate
            return (k * x + t <= self.cfg.max_depth_m) & (np.abs(k * x + t - y) <= self.cfg.outlier_rel * y)

        # the frame's seed is clipped into scale_bounds first: the far cut is then made with a
        # physical scale, so mono-far pixels (sky, a bare wall) that stereo mismatches at its
        # largest disparity cannot nominate themselves with a scale of 0.01
        smin, smax = self.cfg.scale_bounds
        k = min(max(float(np.exp(np.median(lr))), smin), smax)
        inl = select(k)
        if self.initialised:
            g_prior = select(self.scale)
            if int(inl.sum()) < 1.25 * int(g_prior.sum()):
                k, inl = self.scale, g_prior
        for _ in range(4):
            if int(inl.sum()) < self.cfg.min_points:
                return self._skip(n, int(inl.sum()), f"inliers n={int(inl.sum())} < threshold {self.cfg.min_points}")
            k = float(np.exp(np.median(lr[inl])))
            inl2 = select(k)
            if np.array_equal(inl2, inl):
                break
            inl = inl2
        return self._accept(k, t, n, int(inl.sum()), time_ns, prev_ns)

    def apply(self, mono: NDArray[np.floating]) -> NDArray[np.float32]:
        return (self.scale * np.asarray(mono, dtype=np.float32) + self.offset_m).astype(np.float32)


def theil_sen_line(x: F64, y: F64) -> tuple[float, float]:
    """Theil-Sen estimate of y = s x + t, as ``scipy.stats.theilslopes(y, x)`` computes it
    (median of the pairwise slopes with distinct x; intercept median(y) - s median(x)), nan
    when every x is the same. Written here because importing scipy.stats took a second of CPU
    at every start of the stack, for this one function."""
    xa = np.asarray(x, dtype=float).ravel()
    ya = np.asarray(y, dtype=float).ravel()
    dx = xa[:, np.newaxis] - xa
    dy = ya[:, np.newaxis] - ya
    pos = dx > 0
    if not pos.any():
        return math.nan, math.nan
    slope = float(np.median(dy[pos] / dx[pos]))
    return slope, float(np.median(ya) - slope * np.median(xa))


def _theil_sen(x: F64, y: F64) -> tuple[float, float] | None:
    """Theil-Sen slope and intercept of y on x; None when undefined or not increasing."""
    if x.size < 2:
        return None
    with np.errstate(all="ignore"):
        s0, t0 = theil_sen_line(x, y)
    if not (math.isfinite(s0) and math.isfinite(t0)) or s0 <= 0:
        return None
    return float(s0), float(t0)


def reliable_points(
    labels: NDArray[np.int32],
    n_labels: int,
    mono: NDArray[np.floating],
    stereo: NDArray[np.floating],
    cfg: RefineConfig,
) -> tuple[F64, F64]:
    """One (mono, stereo) point per reliable superpixel (see the module docstring).

    ``mono`` and ``stereo`` may be at full resolution; they are sampled onto the labels' grid.
    The superpixel's depth variation is its stereo std/mean (cheaper than percentiles and
    as selective at the thresholds used).
    """
    if cfg.points == "pixels":
        return stereo_pixels(mono, stereo, cfg)
    shape = (labels.shape[0], labels.shape[1])
    mono_g, stereo_g = to_grid(mono, shape), to_grid(stereo, shape)
    # far points are dropped by the filter on the mono side (no selection on the stereo
    # value); only stereo beyond twice that range, where nothing can be an inlier, is
    # left out here so it does not spoil a superpixel's spread
    valid = np.isfinite(stereo_g) & (stereo_g > 0) & (stereo_g < 2.0 * cfg.max_depth_m) & np.isfinite(mono_g)
    total = np.bincount(labels.ravel(), minlength=n_labels)
    cnt, mean, std = group_stats(labels, stereo_g, valid, n_labels)
    _c, m_mean, _s = group_stats(labels, mono_g, valid, n_labels)
    with np.errstate(all="ignore"):
        keep = (cnt >= 3) & (cnt >= cfg.min_coverage * np.maximum(total, 1)) & (std <= cfg.max_rel_spread * mean)
    return m_mean[keep], mean[keep]


def stereo_pixels(mono: NDArray[np.floating], stereo: NDArray[np.floating], cfg: RefineConfig) -> tuple[F64, F64]:
    """``points: pixels``: (mono, stereo) of every pixel with a stereo value and a finite,
    positive mono depth (same shape). Far pixels are left to the filter's cut on the mono side:
    a cut on the stereo value (as the superpixels' spread test needs) selects on the dependent
    variable and biased the scale (docs/depth.md)."""
    m = np.asarray(mono, dtype=np.float64)
    st = np.asarray(stereo, dtype=np.float64)
    if m.shape != st.shape:
        raise ValueError(f"mono shape {m.shape} != stereo shape {st.shape}")
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(st) & (st > 0) & np.isfinite(m) & (m > 0)
    return m[valid], st[valid]
