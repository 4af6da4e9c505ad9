"""Where a metric-against-steps curve passes a baseline: the budget read off a training curve.

Points are dicts with a `step` and the metric `key` (lower is better); NaN points never count as below.
The MVS budget benchmark (families/mvs/curve.py) records these steps and the report reads them back
from the recorded points, so both share this one definition.
"""

from __future__ import annotations

import math


def _below(point: dict, baseline: float, key: str) -> bool:
    """Whether `point[key]` is a finite value below `baseline`."""
    v = point.get(key, math.nan)
    return v is not None and math.isfinite(v) and v < baseline


def crossing_step(points: list[dict], baseline: float, key: str = "overall") -> int | None:
    """The first measured step whose `key` is below `baseline` (None if none is).

    >>> crossing_step([{"step": 1, "overall": 3.0}, {"step": 2, "overall": 1.0}], 2.0)
    2
    """
    for p in points:
        if _below(p, baseline, key):
            return int(p["step"])
    return None


def settled_step(points: list[dict], baseline: float, key: str = "overall") -> int | None:
    """The first measured step from which every later point is below `baseline` (None if the last is not):
    with a constant learning rate the curve is noisy, and a single early dip is not a budget.

    >>> settled_step([{"step": 1, "overall": 1.0}, {"step": 2, "overall": 3.0}, {"step": 3, "overall": 1.0}], 2.0)
    3
    """
    settled = None
    for p in points:
        settled = (settled or int(p["step"])) if _below(p, baseline, key) else None
    return settled
