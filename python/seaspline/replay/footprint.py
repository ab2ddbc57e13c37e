"""The camera's tilt at the footprint's scale where the map cannot represent the terrain
(docs/decisions/20-footprint-blend.md).

The map's normal is smooth and survey-scale; the DVL-local plane of each ping is the
terrain right under the camera but noisy. Which describes the footprint better is measured,
not assumed: both predict every ping's ranges before it is used (the map by ray casting, the
previous ping's DVL plane by intersecting it), and their mean squared prediction errors over
``error_tau_s`` are taken as their error variances. The footprint estimate is the map normal
plus the low-passed (``tau_s``) deviation of the DVL normal from it, weighted by
w = e_map / (e_map + e_dvl) (the inverse-variance weight of the DVL estimate): w is near 0
where the map predicts the ranges better (smooth terrain), near 1 where it cannot follow
the relief (a reef).

Only the camera tilt follows it: the heading stays the map's (a vehicle must not turn
faster than the survey-scale terrain does), and the tilt is the one that best aligns the
camera axis with the footprint normal in the vertical plane of that heading.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]


class FootprintTilt(NamedTuple):
    """One sample's result: the normal the commanded axis is perpendicular to (3,) (in the
    vertical plane of the map's heading), its tilt (deg; above 90 the camera looks back
    past the vertical) and the DVL weight w in [0, 1]."""

    normal: F64
    tilt_deg: float
    weight: float


class FootprintBlend:
    """Blends the map normal toward the DVL-local plane's, weighted by their measured range
    prediction errors.

    Parameters
    ----------
    tau_s : float
        Time constant of the low-passed DVL deviation from the map normal, s.
    error_tau_s : float
        Time constant of the two predictors' mean squared range errors, s.
    """

    def __init__(self, tau_s: float = 2.0, error_tau_s: float = 20.0) -> None:
        if not (tau_s > 0 and error_tau_s > 0 and math.isfinite(tau_s) and math.isfinite(error_tau_s)):
            raise ValueError(f"time constants must be finite and > 0, got {tau_s}, {error_tau_s}")
        self.tau_s = tau_s
        self.error_tau_s = error_tau_s
        self._deviation = np.zeros(3)
        self._err_map = math.nan
        self._err_dvl = math.nan
        self._last_t: float | None = None

    def reset(self) -> None:
        """Forget the deviation, the errors and the time (a new map frame)."""
        self._deviation = np.zeros(3)
        self._err_map = self._err_dvl = math.nan
        self._last_t = None

    @property
    def weight(self) -> float:
        """The DVL weight w = e_map / (e_map + e_dvl); 0 until both errors are known."""
        if not (math.isfinite(self._err_map) and math.isfinite(self._err_dvl)):
            return 0.0
        total = self._err_map + self._err_dvl
        return self._err_map / total if total > 0 else 0.0

    def normal(self, map_normal: ArrayLike) -> F64:
        """The footprint's upward unit normal (3,): ``map_normal`` plus the weighted deviation
        of the DVL plane's (the blend of the last :meth:`update`, in every direction)."""
        n = np.asarray(map_normal, dtype=float) + self.weight * self._deviation
        length = float(np.linalg.norm(n))
        return n / length if length > 0 else np.asarray(map_normal, dtype=float)

    def update(
        self,
        t_s: float,
        map_normal: ArrayLike,
        map_heading_deg: float,
        dvl_normal: ArrayLike | None,
        map_range_error_m: ArrayLike,
        dvl_range_error_m: ArrayLike,
    ) -> FootprintTilt:
        """One sample: the map command's upward ``map_normal`` (3,) and heading (deg), the
        DVL-local plane's upward normal (None when the ping gave none), and this ping's range
        prediction errors (k,) of the map and of the previous DVL plane, m (NaN where a beam
        or a prediction is missing)."""
        dt = 0.0 if self._last_t is None else max(0.0, t_s - self._last_t)
        self._last_t = t_s
        e_map = np.asarray(map_range_error_m, dtype=float)
        e_dvl = np.asarray(dvl_range_error_m, dtype=float)
        both = np.isfinite(e_map) & np.isfinite(e_dvl)
        if both.any():
            # Same beams for both, so neither is scored on beams the other could not predict.
            a = 1.0 - math.exp(-dt / self.error_tau_s)
            m2, d2 = float(np.mean(e_map[both] ** 2)), float(np.mean(e_dvl[both] ** 2))
            self._err_map = m2 if math.isnan(self._err_map) else self._err_map + a * (m2 - self._err_map)
            self._err_dvl = d2 if math.isnan(self._err_dvl) else self._err_dvl + a * (d2 - self._err_dvl)
        nm = np.asarray(map_normal, dtype=float)
        if dvl_normal is not None:
            nd = np.asarray(dvl_normal, dtype=float)
            if np.isfinite(nd).all():
                a = 1.0 - math.exp(-dt / self.tau_s)
                self._deviation += a * ((nd - nm) - self._deviation)
        w = self.weight
        n = nm + w * self._deviation
        h = math.radians(map_heading_deg)
        horizontal = np.array([math.sin(h), math.cos(h), 0.0])
        # The footprint normal seen in the vertical plane of the heading.
        along, up = float(n @ horizontal), float(n[2])
        plane = along * horizontal + np.array([0.0, 0.0, up])
        length = float(np.linalg.norm(plane))
        if not length > 0:
            return FootprintTilt(nm, math.degrees(math.asin(max(-1.0, min(1.0, float(nm[2]))))), w)
        plane /= length
        # Tilt: depression of the camera axis -plane below the horizontal, measured toward
        # the heading (above 90 deg it looks back past the vertical).
        tilt_deg = math.degrees(math.atan2(up, -along))
        return FootprintTilt(plane, tilt_deg, w)
