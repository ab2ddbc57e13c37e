"""Temporal filtering of the DVL-local terrain measurement, the paper's baseline (fig. 2).

The DVL reports one range per beam in its own frame. Low-passing those ranges (the usual way
to calm a noisy bottom) and fitting the plane with the *current* beam directions means the
filtered plane turns with the vehicle: after a turn the stale ranges still describe the old
beam azimuths, the plane is rotated by the turn, and a heading loop on it feeds back on itself.
``seaspline._core.NormalLowPass`` is the alternative that does not: it low-passes the fitted
normal in the world frame.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from seaspline.errors import InvalidInputError, OutOfOrderTimeError

F64 = NDArray[np.float64]


class BeamRangeLowPass:
    """First-order low-pass (time constant ``tau_s``) of each beam's range, in the beam frame.

    A beam without lock (NaN) keeps its last filtered value; the first valid range of a beam
    starts its filter.
    """

    def __init__(self, tau_s: float, n_beams: int) -> None:
        if not tau_s > 0:
            raise InvalidInputError(f"tau_s must be positive, got {tau_s}")
        self.tau_s = tau_s
        self.ranges_m: F64 = np.full(n_beams, np.nan)
        self.t_s: float | None = None

    def update(self, t_s: float, ranges_m: ArrayLike) -> F64:
        """Feed one ping (k,) at ``t_s``; returns the filtered ranges (k,), metres (NaN for a
        beam that has never had lock)."""
        r = np.asarray(ranges_m, dtype=float)
        if r.shape != self.ranges_m.shape:
            raise InvalidInputError(f"expected {self.ranges_m.size} ranges, got shape {r.shape}")
        if not math.isfinite(t_s):
            raise InvalidInputError(f"t_s must be finite, got {t_s}")
        if self.t_s is not None and t_s < self.t_s:
            raise OutOfOrderTimeError(f"t_s {t_s} is before the previous sample {self.t_s}")
        a = 1.0 if self.t_s is None else 1.0 - math.exp(-(t_s - self.t_s) / self.tau_s)
        self.t_s = t_s
        ok = np.isfinite(r)
        start = ok & ~np.isfinite(self.ranges_m)
        self.ranges_m[start] = r[start]
        run = ok & ~start
        self.ranges_m[run] += a * (r[run] - self.ranges_m[run])
        return self.ranges_m.copy()
