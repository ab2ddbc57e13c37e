"""The command ahead of the camera: what the map says now about the ground the vehicle will be
over in ``AHEAD_S`` seconds, so a tilt unit or a heading loop that lags can be led.

Each ping, the point ahead is the navigated position moved by the vehicle's horizontal velocity
over the last ``VELOCITY_WINDOW_S`` (causal: the positions already stepped) times ``AHEAD_S``;
the map's normal there is the surface's at the first hit of a vertical ray from the vehicle's
height at that point. Against the simulated truth (``metrics.json``
``truth.command_ahead_2s_deg``) it is scored beside holding the present command for the same
two seconds, the baseline a look-ahead has to beat.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from numpy.typing import NDArray

from seaspline._core import SplineSurface

F64 = NDArray[np.float64]
#: How far ahead, s (the camera's footprint reached in 2 s).
AHEAD_S = 2.0
#: The velocity is the mean over this much of the track, s.
VELOCITY_WINDOW_S = 2.0
#: Below this speed the point ahead is the point below (m/s): a hovering vehicle has no ahead.
MIN_SPEED_M_S = 0.02
#: The record of a ping without a look-ahead: east, north, and the normal's three components.
NO_AHEAD: tuple[float, float, float, float, float] = (math.nan,) * 5


class LookAhead:
    """The point ahead and the map's normal there (module docstring)."""

    def __init__(self) -> None:
        self._track: deque[tuple[float, float, float]] = deque()

    def reset(self) -> None:
        """A new navigation frame: the velocity starts again."""
        self._track.clear()

    def point(self, t_s: float, position_m: F64) -> tuple[float, float] | None:
        """Remember this ping's position and return the point ahead (east, north m), or None
        before the track spans half the velocity window."""
        e, n = float(position_m[0]), float(position_m[1])
        self._track.append((t_s, e, n))
        while len(self._track) > 2 and t_s - self._track[1][0] >= VELOCITY_WINDOW_S:
            self._track.popleft()
        t0, e0, n0 = self._track[0]
        if t_s - t0 < 0.5 * VELOCITY_WINDOW_S:
            return None
        ve, vn = (e - e0) / (t_s - t0), (n - n0) / (t_s - t0)
        if math.hypot(ve, vn) < MIN_SPEED_M_S:
            return (e, n)
        return (e + AHEAD_S * ve, n + AHEAD_S * vn)

    def normal(
        self, surface: SplineSurface, t_s: float, position_m: F64, max_range_m: float
    ) -> tuple[float, float, float, float, float]:
        """(east, north, normal east, north, up) ahead, NaN where there is none or the map has
        no surface under the point."""
        ahead = self.point(t_s, position_m)
        if ahead is None:
            return NO_AHEAD
        origin = np.array([[ahead[0], ahead[1], float(position_m[2])]])
        hit = surface.intersect(origin, np.array([[0.0, 0.0, -1.0]]), max_range_m=max_range_m)
        uv = np.asarray(hit.uv, dtype=float).reshape(1, 2)
        if not np.isfinite(uv).all():
            return (ahead[0], ahead[1], math.nan, math.nan, math.nan)
        nrm = surface.normals(uv)[0]
        return (ahead[0], ahead[1], float(nrm[0]), float(nrm[1]), float(nrm[2]))
