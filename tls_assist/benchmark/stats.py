"""Small statistics helpers of the benchmark (plain Python, no numpy needed)."""

from __future__ import annotations

import math
from typing import Iterable, Sequence


def percentile(values: Sequence[float], q: float) -> float:
    """The ``q``-th percentile (0..100) with linear interpolation between order statistics (numpy's default).

    p50 of [1, 2, 3, 4] is 2.5; p95 of 1..20 is 19.05. Raises ValueError on an empty sequence.
    """
    if not 0.0 <= q <= 100.0:
        raise ValueError(f"percentile must lie in [0, 100], got {q}")
    data = sorted(float(v) for v in values)
    if not data:
        raise ValueError("percentile of an empty sequence")
    pos = (len(data) - 1) * q / 100.0
    lo, hi = math.floor(pos), math.ceil(pos)
    return data[lo] + (data[hi] - data[lo]) * (pos - lo)


def summary(values: Iterable[float], digits: int = 3) -> dict[str, float | int]:
    """{n, p50, p95, mean, min, max} of milliseconds (rounded to ``digits``)."""
    data = [float(v) for v in values]
    if not data:
        return {"n": 0, "p50": None, "p95": None, "mean": None, "min": None, "max": None}
    r = lambda v: round(v, digits)  # noqa: E731
    return {"n": len(data), "p50": r(percentile(data, 50)), "p95": r(percentile(data, 95)),
            "mean": r(sum(data) / len(data)), "min": r(min(data)), "max": r(max(data))}
