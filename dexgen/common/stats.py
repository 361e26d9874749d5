"""Small statistics shared by the reports: rate intervals."""

from __future__ import annotations

import math


def wilson_interval(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a success rate k / n ((nan, nan) when n is 0)."""
    if n == 0:
        return float("nan"), float("nan")
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    # the bounds bracket p also in floating point (at k = 0 or n they meet it up to rounding)
    return min(p, max(0.0, mid - half)), max(p, min(1.0, mid + half))
