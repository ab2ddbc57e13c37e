"""A dive's beam geometry checked against its own data.

Over a short stretch of track the bottom hits in the world frame lie on one smooth surface.
Beams put on the wrong side of the vehicle (a mirrored beam pair, a mounting rotation taken
with the wrong sign) scatter the same ground as the vehicle turns and rolls. The check fits
one quadratic surface to the hits of each window and compares the scatter about it for the
dive's beams and for alternatives (docs/decisions/22-pd0-import.md: on both real PD0 logs it
separates beam 1 to port from beam 1 to starboard by 1.6x)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from seaspline.frames import beam_directions_world, beam_vectors_body, world_hits_m
from seaspline.io.dive import Samples

F64 = NDArray[np.float64]

#: Windows with fewer hits are skipped; fewer windows than MIN_WINDOWS give no verdict.
MIN_HITS = 40
MIN_WINDOWS = 10
#: An alternative flags the dive's geometry when its scatter is below this fraction of it.
FLAG_RATIO = 0.8


class GeometryCheck(NamedTuple):
    """Median scatter (m) of the world-frame hits about one quadratic surface per window, with
    the dive's beams and with each alternative."""

    scatter_m: float
    alternatives: tuple[tuple[str, float], ...]
    windows: int
    window_s: float

    def better(self) -> tuple[str, float] | None:
        """The alternative that fits clearly better (scatter below FLAG_RATIO of the dive's),
        the best of them; None when the dive's beams fit as well as any."""
        best = min(self.alternatives, key=lambda a: a[1], default=None)
        if best is None or not best[1] < FLAG_RATIO * self.scatter_m:
            return None
        return best

    def line(self) -> str:
        """One line for an import summary."""
        alts = ", ".join(f"{name} {s:.3f} m" for name, s in self.alternatives)
        out = (
            f"beam geometry check: the bottom hits scatter {self.scatter_m:.3f} m about one "
            f"surface per {self.window_s:.0f} s ({self.windows} windows); {alts}"
        )
        flag = self.better()
        if flag is not None:
            out += (
                f". WARNING: {flag[0]} fits the seafloor better: check the DVL's beam "
                "numbering and its mounting (EA)"
            )
        return out

    def as_json(self) -> dict[str, object]:
        flag = self.better()
        return {
            "scatter_m": self.scatter_m,
            "alternatives": dict(self.alternatives),
            "windows": self.windows,
            "window_s": self.window_s,
            "flagged": flag[0] if flag is not None else None,
        }


def window_s_for(samples: Samples) -> float:
    """Window length, s: 10 m of track at the dive's median horizontal speed, within
    [10, 60] s (a stationary vehicle: 60 s)."""
    t = np.asarray(samples.t_s, dtype=float)
    step = np.hypot(np.diff(samples.east_m), np.diff(samples.north_m))
    dt = np.diff(t)
    ok = np.isfinite(step) & (dt > 0)
    if not ok.any():
        return 60.0
    speed = float(np.median(step[ok] / dt[ok]))
    return float(np.clip(10.0 / speed, 10.0, 60.0)) if speed > 0 else 60.0


def seafloor_scatter_m(
    samples: Samples, azimuth_deg: list[float], tilt_deg: list[float], window_s: float
) -> tuple[float, int]:
    """Median over windows of ``window_s`` of the median abs vertical residual, m, of the
    window's world-frame hits (beams at ``azimuth_deg``, ``tilt_deg``) about one quadratic
    surface fitted to them, and the number of windows with at least MIN_HITS hits (NaN, 0
    without any)."""
    s = samples
    body = beam_vectors_body(azimuth_deg, tilt_deg)
    dirs = beam_directions_world(s.heading_deg, s.pitch_deg, s.roll_deg, body)
    pos = np.column_stack([s.east_m, s.north_m, s.up_m])
    hits = world_hits_m(pos, s.ranges_m, dirs)
    t = np.asarray(s.t_s, dtype=float)
    finite_t = t[np.isfinite(t)]
    if finite_t.size == 0:
        return float("nan"), 0
    scatter = []
    for t0 in np.arange(finite_t.min(), finite_t.max(), window_s):
        p = hits[(t >= t0) & (t < t0 + window_s)].reshape(-1, 3)
        p = p[np.all(np.isfinite(p), axis=1)]
        if len(p) < MIN_HITS:
            continue
        x, y = p[:, 0] - p[:, 0].mean(), p[:, 1] - p[:, 1].mean()
        a = np.column_stack([np.ones_like(x), x, y, x * x, x * y, y * y])
        coef = np.linalg.lstsq(a, p[:, 2], rcond=None)[0]
        scatter.append(float(np.median(np.abs(p[:, 2] - a @ coef))))
    if not scatter:
        return float("nan"), 0
    return float(np.median(scatter)), len(scatter)


def check_beam_geometry(
    samples: Samples,
    azimuth_deg: list[float],
    tilt_deg: list[float],
    alternatives: dict[str, list[float]],
) -> GeometryCheck | None:
    """The scatter with the dive's beam azimuths and with each alternative set of azimuths
    (same tilts); None where the dive has fewer than MIN_WINDOWS windows of bottom lock."""
    window_s = window_s_for(samples)
    ours, windows = seafloor_scatter_m(samples, azimuth_deg, tilt_deg, window_s)
    if windows < MIN_WINDOWS:
        return None
    alts = tuple(
        (name, seafloor_scatter_m(samples, az, tilt_deg, window_s)[0]) for name, az in alternatives.items()
    )
    return GeometryCheck(ours, alts, windows, window_s)
