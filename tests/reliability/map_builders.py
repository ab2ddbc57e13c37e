"""Maps for the map-store reliability tests: one along a straight track (many tiles, so a save
or a load takes noticeable time and runs many chunk tasks), and exact comparison of snapshots."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from seaspline._core import SplineTerrainMap

#: Four Janus beams, 30 deg off vertical (unit vectors, east, north, up).
BEAMS = np.array([[0.35, 0.35, -0.87], [-0.35, 0.35, -0.87], [0.35, -0.35, -0.87], [-0.35, -0.35, -0.87]])


def track_map(pings: int, north_m: float = 0.0, spacing_m: float = 1.0) -> SplineTerrainMap:
    """A map after ``pings`` pings 2 m apart along a track eastwards at ``north_m``, 50 m
    deep, 4.6 m ranges (about one 32 x 32 tile per 16 pings)."""
    m = SplineTerrainMap(spacing_m, (0.0, 0.0), 8, plane_point=[0.0, 0.0, -54.0])
    for k in range(pings):
        m.predict(0.2)
        m.update(np.array([2.0 * k, north_m, -50.0]), BEAMS, np.full(4, 4.6))
    return m


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        x, y = np.asarray(a), np.asarray(b)
        return (
            x.dtype == y.dtype
            and x.shape == y.shape
            and bool(np.array_equal(x, y, equal_nan=x.dtype.kind == "f"))
        )
    return bool(a == b)


def same_snapshot(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Whether two map snapshots are equal exactly (every key, dtype, shape and value; NaN
    equal to NaN)."""
    return _same(a, b)
