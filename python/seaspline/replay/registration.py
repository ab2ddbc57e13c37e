"""The navigation-to-DEM offset B, estimated against the a-priori DEM at the DEM's own
resolution: a point-mass (grid) terrain-relative-navigation filter over the horizontal
offset, with the vertical offset marginalised exactly per grid cell (a Rao-Blackwellised
point-mass filter; Bergman, Ljung & Gustafsson 1999, "Terrain navigation using Bayesian
statistics", IEEE Control Systems 19(3)).

Why it exists (docs/decisions/10-dem-registration.md): in the paper's joint filter B and the
control points share every innovation, and on terrain the knots cannot resolve, the
unresolved relief pushes B along directions the map then follows (measured: B 10-28 m off
on the rough sites with the map error unchanged). Here the spline map lives in the DEM's
frame and the filter holds B fixed; B comes only from matching the beam hits with the DEM
itself, where the DEM's features are sharpest.

Per ping, for every horizontal offset b_h on a grid of ``step_m`` around the estimate, the
beam hits q (navigation frame) give residuals r = q_z - DEM(q_h - b_h); with a common
vertical offset b_z ~ N(m_c, v_c) per cell the residuals' marginal likelihood is Gaussian
and m_c, v_c update by a scalar Kalman step. Four things keep it honest on real data:

- correlated residuals: the same DEM cells are seen by many consecutive pings, and a
  blurred DEM is wrong the same way over its blur length, so a ping's likelihood is tempered
  by the distance moved since the previous ping over the residuals' correlation length,
  measured from the residuals at the estimate (their along-track autocorrelation falling to
  1/e; at least the DEM cell): one independent look per correlation length flown;
- fading memory: the log-likelihood relaxes toward the prior's with a time constant
  (``memory_s``), so B can follow a navigation that is still settling and a confidently
  wrong match is forgotten rather than kept for the rest of the dive;
- robust: a beam whose normalised residual in a cell exceeds ``gate_sigmas`` adds a fixed
  penalty there instead of its Gaussian term and does not move m_c (fish, multipath);
- adaptive noise: the residual sigma (DEM error plus relief finer than the DEM) is
  re-estimated from the innovations at the estimate, bounded, starting from ``sigma_m``.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.ndimage import gaussian_filter, map_coordinates

from seaspline.io.dem import Dem

F64 = NDArray[np.float64]
#: Weight of ``RegistrationSettings.sigma_m`` in the residual-variance running mean, beams.
SIGMA_START_BEAMS = 20


@dataclass(frozen=True)
class RegistrationSettings:
    """Settings of :class:`DemRegistration` (metres, seconds)."""

    #: Prior sigma of the horizontal offset (each axis) and of the vertical one.
    sigma_h_m: float = 2.0
    sigma_z_m: float = 2.0
    #: Random walk of the offset (navigation error drift), m / sqrt(s).
    walk_m_per_sqrt_s: float = 0.02
    #: Initial residual sigma (DEM error plus unresolved relief) and its bounds.
    sigma_m: float = 0.3
    sigma_bounds_m: tuple[float, float] = (0.03, 5.0)
    #: Exponential forgetting of the residual-variance estimate, per inlier beam at the
    #: estimate (a running mean over the first 1/rate of them, the start value counting as
    #: ``SIGMA_START_BEAMS``).
    sigma_rate: float = 0.005
    #: Normalised residual beyond which a beam counts as an outlier in a cell.
    gate_sigmas: float = 4.0
    #: Grid half width in prior sigmas, and the grid step (None: a quarter DEM cell, 0.25-1 m).
    half_width_sigmas: float = 4.0
    step_m: float | None = None
    #: Correlation length of the residuals along the track. None: measured from the
    #: residuals at the estimate (their along-track autocorrelation falling to 1/e), starting
    #: from ``correlation_start_m`` and never below the DEM cell (>= 1 m).
    correlation_m: float | None = None
    correlation_start_m: float = 10.0
    correlation_bounds_m: tuple[float, float] = (1.0, 50.0)
    #: Track length over which the correlation is measured, and how often, m.
    correlation_window_m: float = 300.0
    correlation_every_m: float = 10.0
    #: Fading memory: the horizontal log-likelihood relaxes toward the prior's with this
    #: time constant, s (inf: never), so that B can follow the navigation's error.
    memory_s: float = 120.0
    #: A dead-reckoned navigation's drift, percent of the distance run (0: USBL-aided, its
    #: error bounded). The prior's horizontal sigma grows with the track flown,
    #: sqrt(sigma_h^2 + (drift x track)^2 / 2) per axis (a drift of known size in an unknown,
    #: slowly turning direction), and B may move by the drift over the distance flown in
    #: ``drift_horizon_s`` (docs/decisions/42-bias-under-dead-reckoning.md).
    drift_percent: float = 0.0
    #: The time over which the drift is spread as a random walk in distance, s (finite, > 0).
    drift_horizon_s: float = 120.0
    #: Most grid steps from the centre to an edge; beyond it the grid is coarsened to cover
    #: four posterior sigmas (with a drift; :meth:`DemRegistration._fit_grid`).
    max_half_cells: int = 40


@dataclass(frozen=True)
class RegistrationEstimate:
    """The offset B (3,), m, with its covariance (3, 3), m^2."""

    bias_m: F64
    covariance_m2: F64

    @property
    def sigma_h_m(self) -> float:
        """Largest horizontal standard deviation, m."""
        return float(np.sqrt(np.linalg.eigvalsh(self.covariance_m2[:2, :2])[-1]))

    @property
    def cov_en_m2(self) -> tuple[float, float, float]:
        """The horizontal covariance as (east-east, east-north, north-north), m^2."""
        c = self.covariance_m2
        return (float(c[0, 0]), float(c[0, 1]), float(c[1, 1]))


class DemRegistration:
    """Point-mass estimate of the navigation-to-DEM offset B = navigation - DEM frame.

    Parameters
    ----------
    dem : Dem
        The a-priori DEM (heights up, m; NaN cells are no-data).
    settings : RegistrationSettings
        Prior, drift, noise and grid.
    """

    def __init__(self, dem: Dem, settings: RegistrationSettings | None = None) -> None:
        self.settings = s = settings or RegistrationSettings()
        if not (np.isfinite(s.drift_percent) and s.drift_percent >= 0.0):
            raise ValueError(f"drift_percent must be finite and >= 0, got {s.drift_percent}")
        if not (np.isfinite(s.drift_horizon_s) and s.drift_horizon_s > 0.0):
            raise ValueError(f"drift_horizon_s must be finite and > 0, got {s.drift_horizon_s}")
        e, n, z = np.asarray(dem.east_m, float), np.asarray(dem.north_m, float), np.asarray(dem.up_m, float)
        if e[1] < e[0]:
            e, z = e[::-1], z[:, ::-1]
        if n[1] < n[0]:
            n, z = n[::-1], z[::-1, :]
        self._e0, self._n0 = float(e[0]), float(n[0])
        self._de, self._dn = float(e[1] - e[0]), float(n[1] - n[0])
        self._z = np.ascontiguousarray(z)
        cell_m = max(abs(self._de), abs(self._dn))
        self._correlation_floor_m = max(s.correlation_bounds_m[0], cell_m)
        self.correlation_m = (
            s.correlation_m
            if s.correlation_m is not None
            else max(self._correlation_floor_m, s.correlation_start_m)
        )
        #: Along-track distance and the ping's mean residual at the estimate (for the
        #: correlation length), and the track length at the next measurement, m.
        self._track_m = 0.0
        self._resid_track: deque[tuple[float, float]] = deque()
        self._next_correlation_m = s.correlation_window_m / 10.0
        step = s.step_m if s.step_m is not None else float(np.clip(cell_m / 4.0, 0.25, 1.0))
        half = max(1, int(np.ceil(s.half_width_sigmas * max(s.sigma_h_m, step) / step)))
        self.step_m = self._step0_m = step
        offsets = np.arange(-half, half + 1) * step
        self._oe, self._on = np.meshgrid(offsets, offsets)  # (g, g), east varies along axis 1
        self._centre = np.zeros(2)
        self._estimate: RegistrationEstimate | None = None
        self._logw = self._log_prior()
        self._mz = np.zeros_like(self._logw)
        self._vz = np.full_like(self._logw, s.sigma_z_m**2)
        self.sigma_m = s.sigma_m
        self._sigma_beams = 0
        self._pending_var = 0.0
        self._last_en: F64 | None = None
        self._last_dt_s = 0.2
        #: Counters: pings used, beams used, beam-cell outliers at the estimate, grid shifts.
        self.stats = {"pings": 0, "beams": 0, "outliers": 0, "recentred": 0, "off_dem": 0, "regridded": 0}

    # --- DEM sampling ------------------------------------------------------------------
    def _dem(self, east_m: F64, north_m: F64) -> F64:
        """Bilinear DEM heights at arrays of points (NaN off the DEM or on no-data)."""
        fx = (east_m - self._e0) / self._de
        fy = (north_m - self._n0) / self._dn
        ny, nx = self._z.shape
        i = np.floor(fx).astype(np.int64)
        j = np.floor(fy).astype(np.int64)
        inside = (i >= 0) & (i < nx - 1) & (j >= 0) & (j < ny - 1)
        i, j = np.clip(i, 0, nx - 2), np.clip(j, 0, ny - 2)
        tx, ty = fx - i, fy - j
        z = self._z
        h = (z[j, i] * (1 - tx) + z[j, i + 1] * tx) * (1 - ty) + (
            z[j + 1, i] * (1 - tx) + z[j + 1, i + 1] * tx
        ) * ty
        return np.where(inside, h, np.nan)

    # --- filter ------------------------------------------------------------------------
    def prior_sigma_h_m(self) -> float:
        """The navigation prior's horizontal sigma per axis after the track flown so far, m."""
        s = self.settings
        drift_m = s.drift_percent / 100.0 * self._track_m
        return float(np.sqrt(s.sigma_h_m**2 + 0.5 * drift_m**2))

    def _fit_grid(self) -> None:
        """Size the grid to four posterior sigmas (at least the start's extent): more cells at
        the start's step up to ``max_half_cells``, then coarser steps; back to finer steps
        when the posterior narrows again. The weights, vertical means and variances are
        carried over by bilinear interpolation (new cells: the lowest weight, the mean
        vertical offset, the prior vertical variance). On ground with no horizontal features
        the posterior is the widening prior, so the grid follows it; where the terrain pins B
        it stays fine."""
        s = self.settings
        half = self._logw.shape[0] // 2
        want_m = s.half_width_sigmas * max(self.estimate().sigma_h_m, s.sigma_h_m)
        have_m = half * self.step_m
        coarse = self.step_m > 1.01 * self._step0_m
        if not (want_m > 1.05 * have_m or (coarse and want_m < 0.5 * have_m)):
            return
        new_half = max(1, int(np.ceil(want_m / self._step0_m)))
        new_step = self._step0_m
        if new_half > s.max_half_cells:
            new_half, new_step = s.max_half_cells, want_m / s.max_half_cells
        offsets = np.arange(-new_half, new_half + 1) * new_step
        oe, on = np.meshgrid(offsets, offsets)
        # Fractional indices of the new cells in the old grid (axis 0 north, axis 1 east).
        coords = np.stack([on / self.step_m + half, oe / self.step_m + half])
        w = np.exp(self._logw - self._logw.max())
        mz_fill = float(np.average(self._mz, weights=w))
        floor = float(self._logw.min())
        self._logw = map_coordinates(self._logw, coords, order=1, mode="constant", cval=floor)
        self._mz = map_coordinates(self._mz, coords, order=1, mode="constant", cval=mz_fill)
        self._vz = map_coordinates(self._vz, coords, order=1, mode="constant", cval=float(s.sigma_z_m**2))
        self._oe, self._on, self.step_m = oe, on, new_step
        self._estimate = None
        self.stats["regridded"] += 1

    def predict(self, dt_s: float) -> None:
        """Drift over ``dt_s`` seconds: the vertical variance grows at once; the horizontal
        spread is applied as a Gaussian blur of the grid once it reaches a third of a step."""
        if not (np.isfinite(dt_s) and dt_s >= 0):
            raise ValueError(f"dt_s must be finite and >= 0, got {dt_s}")
        self._estimate = None
        if np.isfinite(self.settings.memory_s) and dt_s > 0:
            # The horizontal log-likelihood relaxes toward the prior's (hovering with no new
            # ground, B returns to the prior over a few memory time constants). Each cell's
            # vertical variance is not faded: the vertical offset (datum, tide) drifts slowly,
            # which the walk covers, and re-opening it re-opens the along-slope ambiguity
            # (docs/decisions/10-dem-registration.md).
            lam = float(np.exp(-dt_s / self.settings.memory_s))
            self._logw = lam * self._logw + (1.0 - lam) * self._log_prior()
        q = self.settings.walk_m_per_sqrt_s**2 * dt_s
        self._vz += q
        self._last_dt_s = dt_s if dt_s > 0 else self._last_dt_s
        self._add_horizontal_variance(q)

    def _add_horizontal_variance(self, q_m2: float) -> None:
        """Spread the horizontal offset by ``q_m2`` per axis (a Gaussian blur of the grid once
        the pending spread reaches a third of a step)."""
        self._pending_var += q_m2
        if self._pending_var >= (self.step_m / 3.0) ** 2:
            sig = np.sqrt(self._pending_var) / self.step_m
            w = np.exp(self._logw - self._logw.max())
            wb = gaussian_filter(w, sig, mode="constant")
            mzb = gaussian_filter(w * self._mz, sig, mode="constant")
            ok = wb > 1e-300
            self._mz = np.where(ok, mzb / np.where(ok, wb, 1.0), self._mz)
            self._logw = np.log(np.maximum(wb, 1e-300))
            self._pending_var = 0.0
            self._estimate = None

    def update(self, hits_m: ArrayLike, position_en_m: ArrayLike) -> bool:
        """Use one ping: ``hits_m`` (k, 3) beam hits in the navigation frame, m (rows with
        NaN are skipped); ``position_en_m`` (2,) the vehicle's navigated east/north, m, for
        the tempering by distance moved. Returns whether the ping was used."""
        q = np.asarray(hits_m, dtype=float).reshape(-1, 3)
        q = q[np.isfinite(q).all(axis=1)]
        pos = np.asarray(position_en_m, dtype=float)
        if not np.isfinite(pos).all():
            # No position, no distance moved and no tempering: the ping is not used.
            return False
        if self._last_en is None:
            alpha, moved_m = 1.0, 0.0
        else:
            moved_m = float(np.hypot(*(pos - self._last_en)))
            alpha = min(1.0, moved_m / self.correlation_m)
        self._track_m += moved_m
        self._last_en = pos.copy()
        if self.settings.drift_percent > 0.0 and moved_m > 0.0:
            # The drift as a random walk in distance: its variance over the track flown in
            # drift_horizon_s (at the speed of this ping) matches a drift of fixed direction.
            frac = self.settings.drift_percent / 100.0
            speed = moved_m / max(self._last_dt_s, 1e-3)
            horizon_m = max(speed * self.settings.drift_horizon_s, moved_m)
            self._add_horizontal_variance(0.5 * frac * frac * horizon_m * moved_m)
        if len(q) == 0 or alpha <= 0.0:
            return False
        be = self._centre[0] + self._oe
        bn = self._centre[1] + self._on
        # DEM heights (k, g, g) at every hit for every offset.
        d = self._dem(q[:, 0, None, None] - be[None], q[:, 1, None, None] - bn[None])
        if not np.isfinite(d).any():
            self.stats["off_dem"] += 1
            return False
        r = q[:, 2, None, None] - d
        noise = self.sigma_m**2 / alpha
        gate2 = self.settings.gate_sigmas**2
        logw, mz, vz = self._logw.copy(), self._mz.copy(), self._vz.copy()
        best = np.unravel_index(int(np.argmax(self._logw)), logw.shape)
        innov_at_best: list[tuple[float, float]] = []
        used = 0
        for rk in r:
            ok = np.isfinite(rk)
            if not ok[best]:
                continue
            s = vz + noise
            innov = rk - mz
            z2 = np.where(ok, innov**2 / s, 0.0)
            inlier = ok & (z2 <= gate2)
            logw += np.where(inlier, -0.5 * (z2 + np.log(s)), -0.5 * (gate2 + np.log(s)))
            gain = np.where(inlier, vz / s, 0.0)
            mz = mz + gain * np.where(inlier, innov, 0.0)
            vz = vz * (1.0 - gain)
            if inlier[best]:
                innov_at_best.append((float(innov[best]), float(s[best] - noise)))
            else:
                self.stats["outliers"] += 1
            used += 1
        if used == 0:
            return False
        self._logw, self._mz, self._vz = logw - logw.max(), mz, vz
        self._estimate = None
        # Residual variance at the estimate: E[innov^2] = v_c + sigma^2 (untempered sigma).
        # Averaged over all beams so far, the start value counting as SIGMA_START_BEAMS of
        # them, until there are 1/rate (the start value is a guess: forgetting it at the slow
        # rate would leave the first minutes over- or under-confident); then forgotten at the
        # rate.
        lo, hi = self.settings.sigma_bounds_m
        var = self.sigma_m**2
        for innov, v_pred in innov_at_best:
            self._sigma_beams += 1
            rate = max(self.settings.sigma_rate, 1.0 / (SIGMA_START_BEAMS + self._sigma_beams))
            var = (1 - rate) * var + rate * max(innov**2 - v_pred, 0.0)
        self.sigma_m = float(np.clip(np.sqrt(var), lo, hi))
        if self.settings.correlation_m is None:
            resid = r[:, best[0], best[1]] - mz[best]
            resid = resid[np.isfinite(resid)]
            if len(resid) and moved_m > 0.0:
                self._resid_track.append((self._track_m, float(np.mean(resid))))
            if self._track_m >= self._next_correlation_m:
                self._measure_correlation()
        self.stats["pings"] += 1
        self.stats["beams"] += used
        self._recentre()
        if self.settings.drift_percent > 0.0:
            self._fit_grid()
        return True

    def _measure_correlation(self) -> None:
        """Set :attr:`correlation_m` to the along-track lag at which the autocorrelation of the
        pings' mean residuals at the estimate falls to 1/e (linear between lags), within the
        bounds, over the last ``correlation_window_m`` of track and not across gaps wider
        than the DEM cell; kept as it is until 50 pings over a tenth of the window have been
        seen."""
        s = self.settings
        self._next_correlation_m = self._track_m + s.correlation_every_m
        while self._resid_track and self._resid_track[0][0] < self._track_m - s.correlation_window_m:
            self._resid_track.popleft()
        track = np.array(self._resid_track)
        if len(track) < 50 or track[-1, 0] - track[0, 0] < 0.1 * s.correlation_window_m:
            return
        step = 0.25 * self._correlation_floor_m
        grid = np.arange(track[0, 0], track[-1, 0], step)
        x = np.interp(grid, track[:, 0], track[:, 1])
        # Not across gaps (off the DEM, no lock, sparse pings): a straight line drawn over one
        # would read as correlation.
        right = np.clip(np.searchsorted(track[:, 0], grid, side="right"), 1, len(track) - 1)
        valid = (track[right, 0] - track[right - 1, 0]) <= self._correlation_floor_m
        if valid.sum() < 50:
            return
        x = np.where(valid, x - x[valid].mean(), 0.0)
        var = float(np.dot(x, x)) / int(valid.sum())
        if var <= 0.0:
            return
        hi_m = max(s.correlation_bounds_m[1], self._correlation_floor_m)
        lags = np.arange(1, min(int(hi_m / step), x.size // 2) + 1)
        if lags.size == 0:
            return
        pairs = [int(np.count_nonzero(valid[:-k] & valid[k:])) for k in lags]
        rho = np.array([np.dot(x[:-k], x[k:]) / (max(n, 1) * var) for k, n in zip(lags, pairs, strict=True)])
        below = np.flatnonzero(rho < np.exp(-1.0))
        if below.size == 0:
            length = float(lags[-1]) * step
        else:
            k = int(below[0])
            r0, lag0 = (1.0, 0.0) if k == 0 else (float(rho[k - 1]), float(lags[k - 1]))
            frac = (r0 - np.exp(-1.0)) / max(r0 - float(rho[k]), 1e-12)
            length = (lag0 + frac * (float(lags[k]) - lag0)) * step
        self.correlation_m = float(np.clip(length, self._correlation_floor_m, hi_m))

    def _recentre(self) -> None:
        """Shift the grid by whole steps so its centre follows the estimate (new cells start
        at the lowest weight, the mean vertical offset and the prior vertical variance)."""
        est = self.estimate().bias_m[:2] - self._centre
        shift = np.round(est / self.step_m).astype(int)
        half = self._logw.shape[0] // 2
        if np.all(np.abs(shift) <= half // 2):
            return
        floor = float(self._logw.min())
        mz_fill = float(np.average(self._mz, weights=np.exp(self._logw)))
        vz_fill = float(self.settings.sigma_z_m**2)
        self._logw = _shift(self._logw, shift, floor)
        self._mz = _shift(self._mz, shift, mz_fill)
        self._vz = _shift(self._vz, shift, vz_fill)
        self._centre = self._centre + shift * self.step_m
        self._estimate = None
        self.stats["recentred"] += 1

    def _log_prior(self) -> F64:
        """The prior's log-density on the grid as it stands (zero mean, ``sigma_h_m``)."""
        be = self._centre[0] + self._oe
        bn = self._centre[1] + self._on
        out: F64 = -0.5 * (be**2 + bn**2) / max(self.prior_sigma_h_m(), 1e-9) ** 2
        return out

    def estimate(self) -> RegistrationEstimate:
        """The posterior mean and covariance of B = (east, north, up), m (computed once per
        change of the grid: the step asks for it several times per ping)."""
        if self._estimate is None:
            self._estimate = self._compute_estimate()
        return self._estimate

    def _compute_estimate(self) -> RegistrationEstimate:
        w = np.exp(self._logw - self._logw.max())
        w /= w.sum()
        be = self._centre[0] + self._oe
        bn = self._centre[1] + self._on
        x = np.stack([be, bn, self._mz]).reshape(3, -1)
        mean = x @ w.ravel()
        dx = x - mean[:, None]
        cov = (dx * w.ravel()) @ dx.T
        cov[2, 2] += float(np.sum(w * self._vz))
        # A grid's own resolution: a posterior within one cell is not known better than it.
        cov[0, 0] += self.step_m**2 / 12.0
        cov[1, 1] += self.step_m**2 / 12.0
        return RegistrationEstimate(mean, cov)


class RegistrationTrack(NamedTuple):
    """The registration's estimate after each ping: B (n, 3), m, and its horizontal covariance
    (n, 3) as (east-east, east-north, north-north), m^2."""

    bias_m: F64
    cov_en_m2: F64


def register_pings(
    reg: DemRegistration, t_s: ArrayLike, hits_m: ArrayLike, position_en_m: ArrayLike
) -> RegistrationTrack:
    """Feed ``reg`` every ping in turn, without a map: ``t_s`` (n,), s; ``hits_m`` (n, k, 3)
    the beam hits in the navigation frame, m; ``position_en_m`` (n, 2) the navigated
    east/north, m. What ``run --bias registration`` does ping by ping, alone."""
    t = np.asarray(t_s, dtype=float)
    q = np.asarray(hits_m, dtype=float)
    pos = np.asarray(position_en_m, dtype=float)
    n = len(t)
    bias, cov = np.full((n, 3), np.nan), np.full((n, 3), np.nan)
    for i in range(n):
        if i > 0:
            reg.predict(float(t[i] - t[i - 1]))
        reg.update(q[i], pos[i])
        est = reg.estimate()
        bias[i] = est.bias_m
        cov[i] = est.cov_en_m2
    return RegistrationTrack(bias, cov)


def _shift(a: F64, shift: NDArray[np.int_], fill: float) -> F64:
    """``a`` moved by ``shift`` (east, north) cells toward negative indices (the grid
    follows a positive offset), new cells set to ``fill``."""
    out = np.full_like(a, fill)
    se, sn = int(shift[0]), int(shift[1])
    ny, nx = a.shape
    src_j = slice(max(sn, 0), ny + min(sn, 0))
    dst_j = slice(max(-sn, 0), ny + min(-sn, 0))
    src_i = slice(max(se, 0), nx + min(se, 0))
    dst_i = slice(max(-se, 0), nx + min(-se, 0))
    out[dst_j, dst_i] = a[src_j, src_i]
    return out
