"""Rates with confidence intervals.

The Wilson score interval (Wilson 1927) for a binomial proportion ``k / n``::

    centre = (p + z²/2n) / (1 + z²/n)
    half   = z / (1 + z²/n) · sqrt(p(1-p)/n + z²/4n²)

with ``z`` the two-sided normal quantile (1.959964 for 95 %, from scipy). Unlike the normal
approximation it stays inside [0, 1] and is meaningful at k = 0 (0 collisions in 200 flights:
upper bound 1.88 %), which is exactly the regime the campaign targets.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from scipy.stats import norm


def z_for(confidence: float) -> float:
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence}")
    return float(norm.ppf(0.5 + confidence / 2.0))


def wilson_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of ``k`` successes in ``n`` trials; (0, 1) when n == 0."""
    if n < 0 or k < 0 or k > n:
        raise ValueError(f"need 0 <= k <= n, got k={k}, n={n}")
    if n == 0:
        return (0.0, 1.0)
    z = z_for(confidence)
    p = k / n
    z2n = z * z / n
    denom = 1.0 + z2n
    centre = (p + z2n / 2.0) / denom
    half = z / denom * math.sqrt(p * (1.0 - p) / n + z * z / (4.0 * n * n))
    lo, hi = max(0.0, centre - half), min(1.0, centre + half)
    # exact at the edges (floating rounding otherwise leaves 1e-17 instead of 0)
    if k == 0:
        lo = 0.0
    if k == n:
        hi = 1.0
    return (lo, hi)


@dataclass(frozen=True)
class Rate:
    """``k`` of ``n`` with its Wilson interval."""

    k: int
    n: int
    lo: float
    hi: float
    confidence: float = 0.95

    @property
    def value(self) -> float:
        return self.k / self.n if self.n else math.nan

    @staticmethod
    def of(k: int, n: int, confidence: float = 0.95) -> Rate:
        lo, hi = wilson_interval(k, n, confidence)
        return Rate(k, n, lo, hi, confidence)

    def as_dict(self) -> dict[str, float | int | None]:
        return {
            "k": self.k,
            "n": self.n,
            "rate": None if self.n == 0 else round(self.value, 6),
            "ci_lo": round(self.lo, 6),
            "ci_hi": round(self.hi, 6),
            "confidence": self.confidence,
        }

    def format(self) -> str:
        if self.n == 0:
            return "n/a (0 flights)"
        return f"{100 * self.value:.1f} % [{100 * self.lo:.1f}, {100 * self.hi:.1f}] ({self.k}/{self.n})"
