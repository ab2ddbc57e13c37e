"""Map self-consistency at line crossings and revisits: the height difference between beam hits
of different passes over the same ground.

A navigation that drifts puts the ground seen on one pass somewhere else than the same ground
seen on the next; where the two passes cross, hits at the same navigated position disagree in
height by the slope times the drift. With B estimated, each hit is moved into the DEM's frame
by the B of its own ping, and the disagreement that remains is the range noise and the relief
within the pairing radius. The measure needs no truth and no map, so it applies to real logs.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

F64 = NDArray[np.float64]

#: Hits closer than this horizontally are the same ground, m.
PAIR_RADIUS_M = 0.25
#: Hits closer in time than this are the same pass, s.
MIN_GAP_S = 60.0
#: At most this many hits are paired (evenly thinned beyond it), so a long dive stays cheap.
MAX_HITS = 200_000


class CrossingDisagreement(NamedTuple):
    """|height difference| between hit pairs of different passes, m, and the pair count."""

    median_m: float
    p95_m: float
    pairs: int

    def as_json(self) -> dict[str, float | int]:
        return {"median_m": self.median_m, "p95_m": self.p95_m, "pairs": self.pairs}


def crossing_disagreement(
    t_s: F64,
    hits_m: F64,
    bias_m: F64 | None = None,
    radius_m: float = PAIR_RADIUS_M,
    min_gap_s: float = MIN_GAP_S,
) -> CrossingDisagreement:
    """Height disagreement between passes.

    Parameters
    ----------
    t_s : (n,) ping times, s.
    hits_m : (n, k, 3) beam hits in the navigation frame (east, north, up), m; NaN rows skipped.
    bias_m : (n, 3) B per ping (navigation minus DEM frame), m, subtracted from each ping's
        hits; None: the hits as navigated (B held at zero). Pings whose B is NaN are skipped.
    radius_m : horizontal pairing radius, m.
    min_gap_s : least time between the two hits of a pair, s.

    Returns
    -------
    CrossingDisagreement
        NaN median and p95 with 0 pairs when no two passes meet.
    """
    t = np.asarray(t_s, dtype=float)
    q = np.asarray(hits_m, dtype=float)
    if q.ndim != 3 or q.shape[0] != t.shape[0] or q.shape[2] != 3:
        raise ValueError(f"hits_m must be (n, k, 3) with n = len(t_s) = {t.shape[0]}, got {q.shape}")
    if bias_m is not None:
        b = np.asarray(bias_m, dtype=float)
        if b.shape != (t.shape[0], 3):
            raise ValueError(f"bias_m must be ({t.shape[0]}, 3), got {b.shape}")
        q = q - b[:, None, :]
    times = np.broadcast_to(t[:, None], q.shape[:2]).reshape(-1)
    pts = q.reshape(-1, 3)
    ok = np.isfinite(pts).all(axis=1) & np.isfinite(times)
    pts, times = pts[ok], times[ok]
    if len(pts) > MAX_HITS:
        keep = np.linspace(0, len(pts) - 1, MAX_HITS).astype(np.int64)
        pts, times = pts[keep], times[keep]
    if len(pts) < 2:
        return CrossingDisagreement(float("nan"), float("nan"), 0)
    pairs = cKDTree(pts[:, :2]).query_pairs(radius_m, output_type="ndarray")
    if len(pairs):
        pairs = pairs[np.abs(times[pairs[:, 0]] - times[pairs[:, 1]]) >= min_gap_s]
    if len(pairs) == 0:
        return CrossingDisagreement(float("nan"), float("nan"), 0)
    dz = np.abs(pts[pairs[:, 0], 2] - pts[pairs[:, 1], 2])
    return CrossingDisagreement(float(np.median(dz)), float(np.percentile(dz, 95)), len(pairs))
