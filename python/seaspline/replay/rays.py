"""A range sensor's pings in the step (the measurement seam, 2026-12-25): each ping of a dive's
sensor (a multibeam's swath, :class:`~seaspline.io.sensors.RaySet`) is predicted by the map
before it is used, then goes into the map in one batch update; the DVL's own phases (the
DVL-local plane, the online swath, the footprint blend, the relock) stay the DVL's.

What each sensor did is tallied in :class:`SensorTally` (``metrics.json`` ``sensors``):
- the rays, the super-rays the map took (one per relief-correlation cell of a ping:
  :func:`bin_rays`) and of those the used, gated out and skipped, and the pings that came
  before the map started (not used);
- each ping's rays predicted before the ping (held back from the update): the median absolute
  range error of the map's prediction, and of the *previous ping's own swath*
  (:func:`swath_prediction`), the baseline a map must beat: a sensor that sees the ground
  again one ping later predicts itself well where the ground does not change along track.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from seaspline.io.sensors import RaySet

F64 = NDArray[np.float64]
#: The Newton iterations of :func:`swath_prediction`'s ray intersection.
_SWATH_ITERATIONS = 12


def swath_prediction(previous: RaySet, current: RaySet, max_range_m: float = 1.0e4) -> F64:
    """The ranges (k,) of ``current``'s rays predicted from ``previous``'s soundings alone.

    The previous swath is a height profile across track: its soundings ordered along their
    principal horizontal axis s, heights interpolated linearly in s (held beyond its ends)
    and carried unchanged along track. Each current ray meets that surface where
    origin_up + t d_up = h(s(origin + t d)), found by Newton's method from the profile's
    median height. NaN where the previous ping has fewer than two soundings, a ray points up,
    or the iteration does not settle within 1 um.
    """
    k = len(current.ranges_m)
    out = np.full(k, np.nan)
    pts = previous.points_m()
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if len(pts) < 2 or k == 0:
        return out
    centre = pts[:, :2].mean(axis=0)
    xy = pts[:, :2] - centre
    # The swath's across-track axis: its soundings' principal horizontal direction.
    _, _, vt = np.linalg.svd(xy, full_matrices=False)
    axis = vt[0]
    s = xy @ axis
    order = np.argsort(s)
    s, h = s[order], pts[order, 2]
    o, d = np.asarray(current.origin_m, dtype=float), np.asarray(current.directions, dtype=float)
    down = d[:, 2] < -1e-6
    slope = np.diff(h) / np.maximum(np.diff(s), 1e-12)
    ds_dt = d[:, :2] @ axis
    s0 = (o[:2] - centre) @ axis
    t = np.where(down, (float(np.median(h)) - o[2]) / np.where(down, d[:, 2], -1.0), np.nan)
    settled = np.zeros(k, dtype=bool)
    # Newton on g(t) = origin_up + t d_up - h(s(t)); h is piecewise linear in s, so it ends
    # exactly on the segment it settles in.
    for _ in range(_SWATH_ITERATIONS):
        st = s0 + t * ds_dt
        seg = np.clip(np.searchsorted(s, st) - 1, 0, len(s) - 2)
        inside = (st >= s[0]) & (st <= s[-1])
        dh = np.where(inside, slope[seg], 0.0)
        g = o[2] + t * d[:, 2] - np.interp(st, s, h)
        dg = d[:, 2] - dh * ds_dt
        step = np.where(np.abs(dg) > 1e-9, g / np.where(np.abs(dg) > 1e-9, dg, 1.0), np.nan)
        t = t - step
        settled = np.abs(step) < 1e-6
    ok = down & settled & (t >= 0.0) & (t <= max_range_m)
    out[ok] = t[ok]
    return out


def bin_rays(rays: RaySet, cell_m: float) -> RaySet:
    """``rays`` as super-rays, one per run of consecutive soundings (in beam order) within
    ``cell_m`` of the run's first, in 3-D: the ray from the origin to the run's mean sounding,
    its sigma the mean's (the rays' variances averaged over the count).

    Rays of one ping within ``cell_m`` see the same relief (the ground finer than the knots,
    correlated over ``cell_m``): used one by one, the map would take the relief as known
    hundreds of times over. Runs along the fan, not horizontal cells: a cell across a wall
    would average its top and its foot into a point in the water (measured on canyon-wall,
    2026-12-25: the map's RMS height error 11.3 m with cells, 1.9 m with no binning).
    ``cell_m`` <= 0 returns ``rays`` unchanged."""
    if not cell_m > 0.0 or len(rays.ranges_m) == 0:
        return rays
    pts = rays.points_m()
    ok = np.all(np.isfinite(pts), axis=1) & (rays.ranges_m > 0)
    pts, var = pts[ok], np.asarray(rays.sigma_m, dtype=float)[ok] ** 2
    groups = np.zeros(len(pts), dtype=np.int64)
    first, g = 0, 0
    for i in range(1, len(pts)):
        d = pts[i] - pts[first]
        if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] > cell_m * cell_m:
            first, g = i, g + 1
        groups[i] = g
    if len(pts) == 0:
        return rays._replace(
            directions=rays.directions[:0], ranges_m=rays.ranges_m[:0], sigma_m=rays.sigma_m[:0]
        )
    counts = np.bincount(groups, minlength=g + 1).astype(float)
    mean = np.column_stack([np.bincount(groups, weights=pts[:, a], minlength=g + 1) for a in range(3)])
    mean = mean / counts[:, None]
    mean_var = np.bincount(groups, weights=var, minlength=g + 1) / counts**2
    chord = mean - np.asarray(rays.origin_m, dtype=float)[None, :]
    ranges = np.linalg.norm(chord, axis=1)
    keep = ranges > 0
    return rays._replace(
        directions=chord[keep] / ranges[keep, None],
        ranges_m=ranges[keep],
        sigma_m=np.sqrt(mean_var[keep]),
    )


def _median_abs(x: F64) -> float:
    x = np.abs(x[np.isfinite(x)])
    return float(np.median(x)) if len(x) else math.nan


@dataclass
class SensorTally:
    """What one range sensor did in a replay (module docstring)."""

    sensor_id: str
    pings: int = 0
    #: Pings before the map started (their rays went nowhere).
    pings_before_map: int = 0
    rays: int = 0
    #: The rays the map took: one per relief cell of a ping (:func:`bin_rays`); ``used``,
    #: ``rejected`` and ``skipped`` count these.
    super_rays: int = 0
    used: int = 0
    rejected: int = 0
    skipped: int = 0
    #: Per ping used: the median |predicted - measured| range of the map's prediction and of
    #: the previous ping's swath (NaN where a ping had none), m.
    map_error_m: list[float] = field(default_factory=list)
    swath_error_m: list[float] = field(default_factory=list)
    #: The ping before, for the swath baseline.
    previous: RaySet | None = None

    def predicted(self, rays: RaySet, map_range_m: F64, max_range_m: float) -> None:
        """Score a ping's held-back predictions: the map's (k,) and the previous swath's."""
        measured = rays.ranges_m
        self.map_error_m.append(_median_abs(map_range_m - measured))
        swath = (
            swath_prediction(self.previous, rays, max_range_m)
            if self.previous is not None
            else np.full(len(measured), np.nan)
        )
        self.swath_error_m.append(_median_abs(swath - measured))

    def summary(self) -> dict[str, Any]:
        """``metrics.json`` ``sensors[id]``: counts, and the prediction errors' medians over
        the pings where both the map and the previous swath predicted (m)."""
        m, w = np.asarray(self.map_error_m), np.asarray(self.swath_error_m)
        both = np.isfinite(m) & np.isfinite(w)
        return {
            "pings": self.pings,
            "pings_before_map": self.pings_before_map,
            "rays": self.rays,
            "super_rays": self.super_rays,
            "used": self.used,
            "rejected": self.rejected,
            "skipped": self.skipped,
            "pings_scored": int(both.sum()),
            "map_prediction_error_m_median": float(np.median(m[both])) if both.any() else None,
            "swath_prediction_error_m_median": float(np.median(w[both])) if both.any() else None,
        }
