"""Causal range predictors scored beside the map on real data, where no truth exists: the
previous ping's DVL-local plane, a flat seafloor at the previous altitude, and the map as it
was some metres of track earlier (the survey-scale prediction). Each predicts a ping's slant
ranges before the ping is used."""

from __future__ import annotations

from collections import deque
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from seaspline._core import SplineSurface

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


class SurveyScalePredictor:
    """Each ping's ranges predicted by the map as it was ``lag_m`` of track earlier: the
    map's prediction of ground it had not seen then, at the scale of the survey.

    The one-ping-ahead prediction rewards a map that fits the rocks the previous pings just
    measured (successive footprints overlap); this one scores what the command needs, the
    terrain a few knot spacings ahead (docs/decisions/13-survey-scale-choice.md "Two-level
    map"). Snapshots of the map's surface are kept every ``snapshot_m`` of track, over the last
    ``lag_m`` plus one.

    Parameters
    ----------
    lag_m : float
        Track length between the map that predicts and the ping it predicts, m (> 0).
    snapshot_m : float
        Track length between kept snapshots, m (> 0).
    """

    def __init__(self, lag_m: float = 10.0, snapshot_m: float = 1.0) -> None:
        if not (lag_m > 0 and snapshot_m > 0 and np.isfinite(lag_m) and np.isfinite(snapshot_m)):
            raise ValueError(f"lag_m and snapshot_m must be finite and > 0, got {lag_m}, {snapshot_m}")
        self.lag_m, self.snapshot_m = lag_m, snapshot_m
        self._track_m = 0.0
        self._last_en: F64 | None = None
        self._snaps: deque[tuple[float, SplineSurface]] = deque()

    def reset(self) -> None:
        """Forget the snapshots (a new map frame)."""
        self._snaps.clear()
        self._last_en = None

    def predict(self, position_m: F64, origin: F64, dirs: F64, max_range_m: float) -> F64:
        """This ping's ranges (k,) from the snapshot ``lag_m`` back (NaN where none is that
        old yet, or the ray misses it); call before the ping updates the map."""
        en = np.asarray(position_m[:2], dtype=float)
        if self._last_en is not None and np.isfinite(en).all():
            self._track_m += float(np.hypot(*(en - self._last_en)))
        if np.isfinite(en).all():
            self._last_en = en
        snap = None
        for at_m, surface in reversed(self._snaps):
            if self._track_m - at_m >= self.lag_m:
                snap = surface
                break
        if snap is None:
            return np.full(len(dirs), np.nan)
        hit = snap.intersect(np.repeat(origin[None, :], len(dirs), 0), dirs, max_range_m=max_range_m)
        return np.asarray(hit.range_m, dtype=float)

    def keep(self, surface: Callable[[], SplineSurface]) -> None:
        """After the update: keep the map's surface (``surface()``, called only when a
        snapshot is due) if ``snapshot_m`` of track has passed since the last one."""
        if self._snaps and self._track_m - self._snaps[-1][0] < self.snapshot_m:
            return
        self._snaps.append((self._track_m, surface()))
        while len(self._snaps) > 1 and self._track_m - self._snaps[1][0] >= self.lag_m:
            self._snaps.popleft()
