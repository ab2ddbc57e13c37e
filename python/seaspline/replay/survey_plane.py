"""The survey-scale plane: the prior's plane within 10 m of the vehicle, updated by the DVL's hits.

The command's normal (docs/decisions/16-survey-scale-plane-update.md). The spline
map holds the relief at its knots; at the 10 m scale its updates tilt the plane with the
rocks the last pings saw, because the relief finer than the knots is taken as independent
noise on every beam. Here the estimate is the plane itself, z = a + b x + c y (x, y east and
north of the navigated position, m), with a Gaussian prior and a generalised-least-squares
update of the prior's *error*:

- **The prior** is the DEM's least-squares plane over the disc (:class:`DemPlanePrior`), with
  the DEM's error model as its covariance: the cells' height error ``dem_vertical_sigma_m``
  through the fit, plus the change of the plane over the DEM's misregistration
  ``dem_horizontal_sigma_m`` (central differences of the plane's slopes one sigma east, west,
  north and south). A good DEM is trusted; one that changes fast under a shift is not. The
  offset ``a`` is left free (the navigation's depth and the DEM's datum are not the plane's
  business).
- **The measurements** are the hits' heights above the DEM (bilinear), averaged in
  ``bin_m`` squares (a data reduction). Residuals, not heights: the hits cover the track
  behind the vehicle, not the disc, and on curved ground a plane through them is not the
  disc's plane; the DEM's own curvature cancels in the residual.
- **Their errors are correlated**, which is what keeps the rocks out of the plane: relief of
  sigma ``relief_sigma_m`` with a Gaussian correlation over a length chosen among
  :data:`CORRELATION_LENGTHS_M` by the running likelihood of the bins' residuals, plus the
  DEM's error, correlated over a cell, plus each bin's own noise ``hit_sigma_m`` / sqrt(n).
  A hundred pings over the same rock are then one look at it, not a hundred. The relief
  sigma is tracked from the bins' residuals about the correction (the median of r^2 against
  its chi-square value), bounded below by ``relief_floor_m``.
- Bins older than ``keep_s`` are dropped: the navigation drifts, and an old pass may no
  longer lie where it was recorded.

Without a DEM (online) the bins hold the hits' own heights and the prior is the map command's
normal, slopes of sigma ``map_slope_sigma_deg`` (:class:`MapPlanePrior`); the update takes the
prior's plane off the heights first, so what it fits is again the prior's error.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from seaspline._core import HeightGrid
from seaspline.io.dem import Dem

F64 = NDArray[np.float64]

#: Median of a chi-square variable with one degree of freedom: median(r^2) / this is a
#: robust variance of r.
_CHI2_1_MEDIAN = 0.45493642311957283
#: The relief's correlation lengths the likelihood chooses among, m.
CORRELATION_LENGTHS_M = (1.0, 2.0, 4.0, 8.0)
#: The prior's offset sigma, m, in the estimate it returns alone (the update takes the offset
#: as free).
_OFFSET_SIGMA_M = 100.0


@dataclass(frozen=True)
class SurveyPlaneSettings:
    """Settings of :class:`SurveyPlane` (distances in m, times in s)."""

    radius_m: float = 10.0
    #: The bins' side, m: a data reduction (their errors' correlation is modelled).
    bin_m: float = 1.0
    keep_s: float = 600.0
    #: The DEM cells' height error, m; 0 = from the DEM's roughness at its own resolution
    #: (:func:`dem_roughness_m`).
    dem_vertical_sigma_m: float = 0.0
    dem_horizontal_sigma_m: float = 3.0
    #: The prior's slopes are never known better than this, deg (an exact, planar DEM would
    #: otherwise leave the data no weight and the covariance singular).
    dem_slope_floor_deg: float = 0.1
    relief_floor_m: float = 0.05
    #: First relief sigma, m, and the share of the way the tracked sigma moves toward each
    #: ping's robust estimate (in log).
    relief_start_m: float = 0.3
    relief_rate: float = 0.05
    #: A bin's own noise (range and navigation), m, divided by sqrt(hits in it).
    hit_sigma_m: float = 0.1
    #: The DEM's cell, m, over which its error is correlated (0: the DEM's own resolution).
    dem_cell_m: float = 0.0
    #: Without a DEM, the map's plane as the prior: its slopes' sigma, deg.
    map_slope_sigma_deg: float = 3.0


class PlaneEstimate(NamedTuple):
    """A plane z = a + b x + c y around a point (x, y east and north of it, m)."""

    #: [a (m), b, c] and its covariance (3, 3).
    coef: F64
    cov: F64
    #: Bins that took part (0: the prior alone).
    bins: int

    @property
    def normal(self) -> F64:
        """Upward unit normal (3,)."""
        n: F64 = np.array([-self.coef[1], -self.coef[2], 1.0])
        return n / float(np.linalg.norm(n))

    @property
    def heading_sigma_deg(self) -> float:
        """One-sigma of the uphill heading atan2(b, c), deg (linearised; inf on a flat plane)."""
        b, c = float(self.coef[1]), float(self.coef[2])
        g2 = b * b + c * c
        if g2 <= 0.0:
            return math.inf
        j = np.array([c / g2, -b / g2])
        return math.degrees(math.sqrt(max(float(j @ self.cov[1:, 1:] @ j), 0.0)))

    @property
    def tilt_sigma_deg(self) -> float:
        """One-sigma of the slope's angle, deg (linearised along the gradient)."""
        b, c = float(self.coef[1]), float(self.coef[2])
        g = math.hypot(b, c)
        u = np.array([b, c]) / g if g > 0.0 else np.array([1.0, 0.0])
        var = float(u @ self.cov[1:, 1:] @ u)
        return math.degrees(math.sqrt(max(var, 0.0)) / (1.0 + g * g))


#: A prior: (east_m, north_m, the map command's upward normal (3,)) -> the plane there, or None
#: where it has none.
PlanePrior = Callable[[float, float, F64], PlaneEstimate | None]


def dem_roughness_m(dem: Dem) -> float:
    """A robust height-noise sigma of the DEM's cells, m: the median absolute five-point
    Laplacian (4 z0 minus the four neighbours; for white noise of sigma, its sigma is
    sqrt(20) sigma) as a normal sigma. True curvature adds to it, so it is an upper bound of
    the noise at the DEM's own resolution."""
    z = np.asarray(dem.up_m, dtype=float)
    if min(z.shape) < 3:
        return 0.0
    lap = 4.0 * z[1:-1, 1:-1] - z[:-2, 1:-1] - z[2:, 1:-1] - z[1:-1, :-2] - z[1:-1, 2:]
    lap = lap[np.isfinite(lap)]
    if len(lap) == 0:
        return 0.0
    return float(1.482602218505602 * np.median(np.abs(lap)) / math.sqrt(20.0))


def settings_for_dem(settings: SurveyPlaneSettings, dem: Dem) -> SurveyPlaneSettings:
    """``settings`` with what the DEM decides where they are 0: its cell, and its cells' height
    error from their roughness."""
    vertical = settings.dem_vertical_sigma_m or dem_roughness_m(dem)
    cell = settings.dem_cell_m or dem.resolution_m
    return dataclasses.replace(settings, dem_vertical_sigma_m=vertical, dem_cell_m=cell)


class DemPlanePrior:
    """The DEM's plane within ``settings.radius_m`` of a navigated position, with its error
    model as covariance (module docstring).

    The plane is fitted to the DEM's bilinear surface sampled on a lattice that moves with the
    position (``sample_m`` apart, at most half a cell), so it changes continuously along the
    track: fitted to the cells themselves, it steps as each cell enters or leaves the disc
    (on a 5 m DEM a 10 m disc holds about 12). The samples' noise is the cells', so the fit's
    covariance is the cells' variance times (A^T A)^-1 scaled by the samples a cell holds.
    """

    def __init__(self, grid: HeightGrid, cell_m: float, settings: SurveyPlaneSettings) -> None:
        self.grid, self.settings = grid, settings
        r = settings.radius_m
        step = min(1.0, 0.5 * cell_m)
        k = math.ceil(r / step)
        x, y = np.meshgrid(np.arange(-k, k + 1) * step, np.arange(-k, k + 1) * step)
        inside = x * x + y * y <= r * r
        self.xy = np.column_stack([x[inside], y[inside]])
        self.a = np.column_stack([np.ones(len(self.xy)), self.xy])
        # The normal matrix of a disc the DEM covers whole: the same for every position.
        self.full_inv = np.linalg.inv(self.a.T @ self.a)
        self.samples_per_cell = (cell_m / step) ** 2

    def _fit(self, east_m: float, north_m: float) -> tuple[F64, F64] | None:
        z = np.asarray(self.grid.height(self.xy + np.array([east_m, north_m])), dtype=float)
        ok = np.isfinite(z)
        # Half the disc at least: a plane over a sliver of DEM is not the disc's.
        if ok.sum() < max(3, len(z) // 2):
            return None
        if ok.all():
            return self.full_inv @ (self.a.T @ z), self.full_inv
        a = self.a[ok]
        inv = np.linalg.inv(a.T @ a)
        return inv @ (a.T @ z[ok]), inv

    def __call__(self, east_m: float, north_m: float, map_normal: F64 | None = None) -> PlaneEstimate | None:
        """The prior at (east_m, north_m) (``map_normal`` unused); None where the DEM does not
        cover half the disc."""
        s = self.settings
        fit = self._fit(east_m, north_m)
        if fit is None:
            return None
        coef, inv = fit
        cov = s.dem_vertical_sigma_m**2 * self.samples_per_cell * inv
        sh = s.dem_horizontal_sigma_m
        for de, dn in ((sh, 0.0), (0.0, sh)):
            hi, lo = self._fit(east_m + de, north_m + dn), self._fit(east_m - de, north_m - dn)
            if hi is not None and lo is not None:
                d = np.zeros(3)
                d[1:] = 0.5 * (hi[0][1:] - lo[0][1:])
                cov = cov + np.outer(d, d)
        cov[0, 0] += _OFFSET_SIGMA_M**2
        floor = math.tan(math.radians(s.dem_slope_floor_deg)) ** 2
        cov[1, 1] += floor
        cov[2, 2] += floor
        return PlaneEstimate(coef, cov, 0)


class MapPlanePrior:
    """Without a DEM: the map's own plane over the disc (its command's normal) as a weak prior,
    slopes of sigma ``tan(map_slope_sigma_deg)``, so the bins decide wherever they span the
    disc and the map fills in where they do not (a first pass's cross-track slope)."""

    def __init__(self, settings: SurveyPlaneSettings) -> None:
        self.settings = settings

    def __call__(self, east_m: float, north_m: float, map_normal: F64) -> PlaneEstimate | None:
        n = np.asarray(map_normal, dtype=float)
        if not (np.all(np.isfinite(n)) and n[2] > 0.0):
            return None
        s2 = math.tan(math.radians(self.settings.map_slope_sigma_deg)) ** 2
        coef = np.array([0.0, -n[0] / n[2], -n[1] / n[2]])
        return PlaneEstimate(coef, np.diag([_OFFSET_SIGMA_M**2, s2, s2]), 0)


def zero_height(xy_m: F64) -> F64:
    """The online reference surface: heights above z = 0 (the hits' own heights)."""
    return np.zeros(len(np.asarray(xy_m).reshape(-1, 2)))


class SurveyPlane:
    """Bins the hits' heights above the prior surface and updates a prior plane with them
    (module docstring).

    ``reference_height`` maps points (k, 2) east/north, m, to the prior's heights (k,), m (NaN
    where it has none). ``add`` the hits of each ping, then ``estimate`` the plane around the
    navigated position.
    """

    def __init__(
        self,
        reference_height: Callable[[F64], F64] | None,
        settings: SurveyPlaneSettings | None = None,
    ) -> None:
        self.settings = settings or SurveyPlaneSettings()
        #: Without a reference surface the bins hold the hits' own heights.
        self.absolute = reference_height is None
        self.reference_height = reference_height or zero_height
        self.reset()

    def reset(self) -> None:
        """Forget the hits and the relief (a new navigation frame)."""
        # (i, j) -> [hits, sum east, sum north, sum residual up, last time]
        self._bins: dict[tuple[int, int], list[float]] = {}
        self.relief_sigma_m = self.settings.relief_start_m
        self._loglik = np.zeros(len(CORRELATION_LENGTHS_M))
        self._scored = 0
        #: The relief's correlation length in use, m.
        self.length_m = math.nan

    def add(self, t_s: float, hits_m: F64) -> None:
        """Bin the map-frame hits (k, 3), m, seen at ``t_s``; rows that are not finite, or
        off the prior, are skipped."""
        h = np.asarray(hits_m, dtype=float).reshape(-1, 3)
        h = h[np.all(np.isfinite(h), axis=1)]
        if len(h) == 0:
            return
        dz = h[:, 2] - np.asarray(self.reference_height(h[:, :2]), dtype=float)
        size = self.settings.bin_m
        for (e, n, _), r in zip(h, dz, strict=True):
            if not math.isfinite(r):
                continue
            key = (math.floor(e / size), math.floor(n / size))
            b = self._bins.get(key)
            if b is None:
                self._bins[key] = [1.0, e, n, r, t_s]
            else:
                b[0] += 1.0
                b[1] += e
                b[2] += n
                b[3] += r
                b[4] = t_s

    def _bins_near(self, t_s: float, east_m: float, north_m: float) -> F64:
        """Rows [x, y, mean residual up, hits] of the fresh bins whose centroid lies in the disc."""
        s = self.settings
        size, r = s.bin_m, s.radius_m
        i0, i1 = math.floor((east_m - r) / size), math.floor((east_m + r) / size)
        j0, j1 = math.floor((north_m - r) / size), math.floor((north_m + r) / size)
        rows = []
        stale = []
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                b = self._bins.get((i, j))
                if b is None:
                    continue
                if t_s - b[4] > s.keep_s:
                    stale.append((i, j))
                    continue
                x, y = b[1] / b[0] - east_m, b[2] / b[0] - north_m
                if x * x + y * y <= r * r:
                    rows.append((x, y, b[3] / b[0], b[0]))
        for key in stale:
            del self._bins[key]
        return np.array(rows, dtype=float).reshape(-1, 4)

    def estimate(self, t_s: float, east_m: float, north_m: float, prior: PlaneEstimate) -> PlaneEstimate:
        """The posterior plane around (east_m, north_m): ``prior`` (in the same local frame)
        plus the correction plane the bins in the disc say. The correction's offset is free
        (a flat prior: it is the DEM's datum and the navigation's depth), its slopes' prior is
        zero with the prior's slope covariance; the bins' errors are correlated (the relief
        over a length, the DEM's error over a cell). The length is the one with the best
        running likelihood (restricted: the offset integrated out); the relief sigma is
        tracked from the bins' residuals."""
        s = self.settings
        rows = self._bins_near(t_s, east_m, north_m)
        if len(rows) == 0:
            return prior
        n = len(rows)
        a = np.column_stack([np.ones(n), rows[:, 0], rows[:, 1]])
        z = rows[:, 2]
        if self.absolute:
            # Heights, not residuals above a surface that is the prior: the correction is what
            # they say beyond the prior's plane.
            z = z - a[:, 1:] @ prior.coef[1:]
        d2 = (rows[:, None, 0] - rows[None, :, 0]) ** 2 + (rows[:, None, 1] - rows[None, :, 1]) ** 2
        # The bins' error covariance less the relief: each bin's own noise, and the DEM's
        # error, correlated within a cell (it does not average down over the bins in it).
        base = np.diag(s.hit_sigma_m**2 / rows[:, 3])
        if s.dem_vertical_sigma_m > 0 and s.dem_cell_m > 0:
            base = base + s.dem_vertical_sigma_m**2 * np.exp(-0.5 * d2 / s.dem_cell_m**2)
        lengths = np.asarray(CORRELATION_LENGTHS_M)
        # Stacked over the lengths: C_k = base + relief^2 rho_k, its Cholesky, A and z whitened.
        cov_e = base[None] + self.relief_sigma_m**2 * np.exp(
            -0.5 * d2[None] / np.square(lengths)[:, None, None]
        )
        chol = np.linalg.cholesky(cov_e)
        wa = np.linalg.solve(chol, np.broadcast_to(a, (len(lengths), n, 3)))
        wz = np.linalg.solve(chol, np.broadcast_to(z[:, None], (len(lengths), n, 1)))[..., 0]
        # Information of the correction: A^T C_k^-1 A plus the prior's on the slopes alone.
        info = np.einsum("kni,knj->kij", wa, wa)
        info[:, 1:, 1:] += np.linalg.inv(prior.cov[1:, 1:])[None]
        atz = np.einsum("kni,kn->ki", wa, wz)
        theta = np.linalg.solve(info, atz[..., None])[..., 0]
        if n >= 3:
            # -2 log L = z^T (C + A P A^T)^-1 z + log det(C + A P A^T), by Woodbury; the terms
            # the lengths share are left out. Per bin, so pings of any size weigh alike.
            quad = np.einsum("kn,kn->k", wz, wz) - np.einsum("ki,ki->k", atz, theta)
            logdet = (
                2.0 * np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1) + np.linalg.slogdet(info)[1]
            )
            ll = -0.5 * (quad + logdet) / n
            # One disc's bins are too few to choose from alone: a running mean over the pings.
            self._loglik = ll if self._scored == 0 else self._loglik + s.relief_rate * (ll - self._loglik)
            self._scored += 1
        k = int(np.argmax(self._loglik)) if self._scored else 0
        self.length_m = float(lengths[k])
        delta = theta[k]
        cov = np.linalg.inv(info[k])
        if n >= 3:
            r = z - a @ delta
            target = math.sqrt(max(float(np.median(r * r)) / _CHI2_1_MEDIAN, s.relief_floor_m**2))
            step = s.relief_rate * (math.log(target) - math.log(self.relief_sigma_m))
            self.relief_sigma_m = max(s.relief_floor_m, self.relief_sigma_m * math.exp(step))
        return PlaneEstimate(prior.coef + delta, 0.5 * (cov + cov.T), n)
