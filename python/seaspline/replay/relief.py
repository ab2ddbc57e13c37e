"""The relief the map's knots cannot hold, kept where the last beams hit, for the next ping's
range prediction (docs/decisions/13-survey-scale-choice.md "Relief memory").

A cubic spline at a knot spacing of metres is a low-pass of the seafloor: each beam's residual
after the update is relief finer than the knots (and range noise). That relief is the same
rock the next ping's beam sees a few centimetres to a metre further on, so the residuals
predict the next residuals. The memory keeps the vertical residuals of the last ``capacity``
used beams at their hit points and predicts the residual at each new beam's predicted hit by
simple kriging: a Gaussian covariance of length ``l`` with a nugget ``eta`` (both relative to a
unit relief variance), ``c = k*^T (K + eta I)^-1 dz``. Far from every kept hit ``k*`` vanishes and
the prediction is the surface's own.

``l`` and ``eta`` come from the data: a small bank of candidates is scored on every ping's
ranges before they are used (an exponentially weighted mean absolute error), beside the
surface alone, and the best so far predicts. Until ``min_scored`` pings are scored, and
wherever the surface alone scores best, the prediction is the surface's.

The memory only predicts: the map's update, the command and the filter's statistics never see
it.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from seaspline._core import SplineSurface

F64 = NDArray[np.float64]

#: Candidate correlation lengths of the unresolved relief, m.
LENGTHS_M = (0.5, 1.0, 2.0, 4.0)
#: Candidate nuggets: the range noise's variance relative to the relief's.
NUGGETS = (0.1, 1.0)
#: A beam this close to grazing the surface (|n . d| below it) gets no correction.
MIN_INCIDENCE_COS = 0.05


class ReliefCandidate(NamedTuple):
    """One (length, nugget) of the bank."""

    length_m: float
    nugget: float


class ReliefMemory:
    """Vertical residuals of recent beams, and the kriged correction of the next ranges.

    Parameters
    ----------
    capacity : int
        Kept residuals (the last this many used beams), >= 1.
    rate : float
        Weight of each ping's error in the candidates' scores, in (0, 1].
    min_scored : int
        Pings scored before a candidate may replace the surface alone, >= 0.
    """

    def __init__(self, capacity: int = 32, rate: float = 0.05, min_scored: int = 10) -> None:
        if capacity < 1 or not (0 < rate <= 1) or min_scored < 0:
            raise ValueError(
                "capacity >= 1, 0 < rate <= 1 and min_scored >= 0 required, "
                f"got {capacity}, {rate}, {min_scored}"
            )
        self.candidates = [ReliefCandidate(ell, eta) for ell in LENGTHS_M for eta in NUGGETS]
        self._lengths_m = np.array([c.length_m for c in self.candidates])
        self._nuggets = np.array([c.nugget for c in self.candidates])
        self.capacity, self.rate, self.min_scored = capacity, rate, min_scored
        # A ring of the kept residuals: hit (east, north), m, and the residual up, m.
        self._xy = np.zeros((capacity, 2))
        self._dz = np.zeros(capacity)
        self._kept = 0
        self._next = 0
        # Scores: index 0 is the surface alone, then one per candidate.
        self._score = np.zeros(len(self.candidates) + 1)
        self._scored = 0
        self._row = 0  # the row of the scores that predicts (0: the surface alone)
        self._pending: F64 | None = None  # (n_candidates + 1, k) predicted ranges, m

    def reset(self) -> None:
        """Forget the residuals and the scores (a new map frame)."""
        self._kept = self._next = 0
        self._score[:] = 0.0
        self._scored = 0
        self._row = 0
        self._pending = None

    @property
    def chosen(self) -> ReliefCandidate | None:
        """The candidate that predicts now (None: the surface alone)."""
        return None if self._row == 0 else self.candidates[self._row - 1]

    def predict(self, surface_range_m: F64, hit_point_m: F64, normal: F64, directions: F64) -> F64:
        """This ping's ranges (k,), m: the surface's ``surface_range_m`` (k,) corrected by the
        kriged residual at its hits ``hit_point_m`` (k, 3), where the surface's upward unit
        ``normal`` (k, 3) meets the beam ``directions`` (k, 3). Call before the update, then
        :meth:`score` with the ping's measured ranges."""
        k = len(surface_range_m)
        pending = np.repeat(np.asarray(surface_range_m, dtype=float)[None, :], len(self.candidates) + 1, 0)
        cos = np.einsum("ij,ij->i", normal, directions)
        ok = (
            np.isfinite(surface_range_m) & np.isfinite(hit_point_m[:, :2]).all(1) & (cos < -MIN_INCIDENCE_COS)
        )
        if self._kept and ok.any():
            xy = self._xy[: self._kept]
            dz = self._dz[: self._kept]
            q = hit_point_m[ok, :2]
            d2_kept = ((xy[:, None, :] - xy[None, :, :]) ** 2).sum(-1)
            d2_new = ((q[:, None, :] - xy[None, :, :]) ** 2).sum(-1)
            # A vertical step dz of the surface moves the range by dz n_z / (n . d).
            to_range = normal[ok, 2] / cos[ok]
            ell = self._lengths_m[:, None, None]
            # Every candidate's Gram matrix at once (c, n, n), one batched solve.
            gram = np.exp(-0.5 * d2_kept[None] / ell**2) + self._nuggets[:, None, None] * np.eye(len(dz))
            weights = np.linalg.solve(gram, np.broadcast_to(dz, (len(self.candidates), len(dz)))[..., None])
            dz_new = np.exp(-0.5 * d2_new[None] / ell**2) @ weights  # (c, m, 1)
            pending[1:, ok] = surface_range_m[ok][None, :] + dz_new[..., 0] * to_range[None, :]
        self._pending = pending
        out: F64 = pending[self._row].copy()
        assert out.shape == (k,)
        return out

    def score(self, measured_m: F64) -> None:
        """Score each candidate's last prediction on this ping's measured ranges (k,), m (NaN:
        no return)."""
        if self._pending is None:
            return
        err = np.abs(self._pending - measured_m[None, :])
        use = np.isfinite(err).all(0)
        self._pending = None
        if not use.any():
            return
        e = err[:, use].mean(1)
        self._score = e if self._scored == 0 else (1 - self.rate) * self._score + self.rate * e
        self._scored += 1
        self._row = int(np.argmin(self._score)) if self._scored >= self.min_scored else 0

    def remember(self, hit_point_m: F64, residual_up_m: F64) -> None:
        """Keep the vertical residuals (n,), m (measured hit minus the updated surface, up) at
        the measured hits ``hit_point_m`` (n, 3); non-finite ones are skipped."""
        keep = np.isfinite(hit_point_m[:, :2]).all(1) & np.isfinite(residual_up_m)
        for p, dz in zip(hit_point_m[keep, :2], residual_up_m[keep], strict=True):
            self._xy[self._next], self._dz[self._next] = p, dz
            self._next = (self._next + 1) % self.capacity
            self._kept = min(self._kept + 1, self.capacity)


def vertical_residual_m(measured_range_m: F64, surface_range_m: F64, normal: F64, directions: F64) -> F64:
    """The surface's vertical miss along each beam (n,), m: how far up the seafloor is from the
    updated surface where the beam hit, from the measured and the surface's ranges (n,) and the
    surface's upward unit ``normal`` (n, 3) at its hit (NaN where either is missing or the beam
    grazes)."""
    cos = np.einsum("ij,ij->i", normal, directions)
    with np.errstate(invalid="ignore", divide="ignore"):
        dz = (measured_range_m - surface_range_m) * cos / normal[:, 2]
    return np.asarray(np.where(cos < -MIN_INCIDENCE_COS, dz, np.nan))


def surface_normals(surface: SplineSurface, uv: F64) -> F64:
    """The surface's upward unit normals (n, 3) at ``uv`` (n, 2), NaN where ``uv`` is (a ray
    that missed)."""
    out = np.full((len(uv), 3), np.nan)
    ok = np.isfinite(uv).all(1)
    if ok.any():
        out[ok] = surface.normals(uv[ok])
    return out
