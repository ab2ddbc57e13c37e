"""Causal range predictors scored beside the map on real data, where no truth exists: the
previous ping's DVL-local plane and a flat seafloor at the previous altitude. Each predicts a
ping's slant ranges before the ping is used."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


def plane_prediction(plane: tuple[F64, F64] | None, origin: F64, dirs: F64) -> F64:
    """Ranges predicted by the previous ping's DVL-local plane (normal, centroid)."""
    if plane is None:
        return np.full(len(dirs), np.nan)
    n, c = plane
    denom = dirs @ n
    safe = np.where(np.abs(denom) > 1e-9, denom, np.nan)
    t = ((c - origin) @ n) / safe
    return np.asarray(np.where(t > 0, t, np.nan))


def flat_prediction(previous_altitude_m: float, dirs: F64) -> F64:
    """Ranges predicted by a flat seafloor at the previous ping's altitude (NaN: unknown)."""
    if not np.isfinite(previous_altitude_m):
        return np.full(len(dirs), np.nan)
    dz = -dirs[:, 2]
    return np.asarray(np.where(dz > 1e-6, previous_altitude_m / np.where(dz > 1e-6, dz, 1.0), np.nan))
