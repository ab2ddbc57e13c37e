"""Dead reckoning shared by the importers (PD0, ROS bags): recording gaps, navigation
segments and the integration of a velocity over them.

Recording gaps: a time step between kept samples longer than
max(:data:`GAP_MEDIAN_FACTOR` x the median sample interval, :data:`GAP_MIN_S`) is a gap, and
each continuous stretch between gaps is a navigation segment (the ``segment`` column of
``samples.csv``, 0-based). Dead reckoning never integrates across a gap: the first sample of a
segment takes the previous segment's last position (a best guess; the motion during the gap is
unknown) and velocities missing at a segment's start are taken as zero, not carried over from
before the gap."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]

#: A recording gap is a time step longer than this many median ping intervals ...
GAP_MEDIAN_FACTOR = 10.0
#: ... or longer than this many seconds, whichever is larger.
GAP_MIN_S = 30.0


def gap_threshold_s(t: F64) -> float:
    """The recording-gap threshold for sample times ``t`` (s, increasing):
    max(GAP_MEDIAN_FACTOR x median time step, GAP_MIN_S), in s."""
    dt = np.diff(np.asarray(t, dtype=float))
    if len(dt) == 0:
        return GAP_MIN_S
    return max(GAP_MEDIAN_FACTOR * float(np.median(dt)), GAP_MIN_S)


def navigation_segments(t: F64) -> NDArray[np.int64]:
    """Navigation segment (0-based) of each sample time ``t`` (s, increasing, shape (n,)): the
    number of recording gaps (time steps above :func:`gap_threshold_s`) before it."""
    t = np.asarray(t, dtype=float)
    seg = np.zeros(len(t), dtype=np.int64)
    if len(t) > 1:
        seg[1:] = np.cumsum(np.diff(t) > gap_threshold_s(t))
    return seg


def integrate_velocity(velocity_m_s: F64, t_s: F64, segment: NDArray[np.int64]) -> F64:
    """Positions (n, d), m, from world-frame velocities (n, d), m/s, at times ``t_s`` (n,), s,
    within each navigation segment ``segment`` (n,). Sample i moves by its velocity times
    t[i] - t[i-1]; the first sample of a segment does not move, and a sample without a
    velocity (any NaN) holds the segment's last good one (zero before the first)."""
    v = np.array(velocity_m_s, dtype=float)
    t = np.asarray(t_s, dtype=float)
    seg = np.asarray(segment)
    start = np.ones(len(v), dtype=bool)
    start[1:] = seg[1:] != seg[:-1]
    for i in range(len(v)):
        if not np.isfinite(v[i]).all():
            v[i] = 0.0 if start[i] else v[i - 1]
    dt = np.diff(t, prepend=t[0]) if len(t) else t
    dt[start] = 0.0  # no step spans a recording gap
    return np.cumsum(v * dt[:, None], axis=0)
