"""The a-priori map of a simulated site: the one place that turns truth terrain into what a
survey team would have before the dive (a multibeam DEM that misses the small relief).

:func:`apriori_lowpass` is the blur both uses share; :func:`apriori_dem` adds what a real DEM
also has (coarser cells, a horizontal misregistration, noise) and is written into simulated
dive folders; :func:`apriori_surface` fits the blurred terrain directly as the closed-loop
survey's map prior. :func:`wrong_dem` makes the variants whose prior is wrong where its error
model says it is good (docs/decisions/16-survey-scale-plane-update.md).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import gaussian_filter

from seaspline._core import SplineSurface
from seaspline.io.dem import Dem
from seaspline.sim.sites import DemVariant
from seaspline.sim.terrain import Terrain

F64 = NDArray[np.float64]

#: The "shifted" variant's extra misregistration, m (along north-east).
SHIFT_M = 3.0
#: The radius of the disc the "feature-missing" variant flattens, m.
FEATURE_RADIUS_M = 20.0


def apriori_blur_m(site: str, dem_resolution_m: float) -> float:
    """Low-pass width (m) of a site's a-priori DEM: soquel-4's 1 m DEM smooths its corners
    away (paper sec. 4.1), so it is blurred over 12 m; otherwise over one DEM cell."""
    return 12.0 if site == "soquel-4" else dem_resolution_m


def apriori_lowpass(terrain: Terrain, blur_m: float, edge_mode: str = "nearest") -> F64:
    """The large-scale terrain (``terrain.smooth_m`` Gaussian-blurred over ``blur_m``), shaped
    like ``terrain.up_m``. ``edge_mode`` is scipy.ndimage's boundary rule: the dive
    simulator's DEM uses "nearest", the survey prior "reflect"; they differ only within a
    blur width of the edge (docs/decisions/24-a-priori-map.md)."""
    return np.asarray(gaussian_filter(terrain.smooth_m, blur_m / terrain.spacing_m, mode=edge_mode))


def apriori_dem(
    terrain: Terrain,
    blur_m: float,
    dem_resolution_m: float,
    offset_m: tuple[float, float],
    noise_m: float,
    rng: np.random.Generator,
) -> Dem:
    """A DEM as a survey team would have it: :func:`apriori_lowpass` resampled at cell centres
    every ``dem_resolution_m``, misregistered by ``offset_m`` (east, north; the DEM shows the
    terrain that lies ``offset_m`` away) and with white height noise of ``noise_m``."""
    low = apriori_lowpass(terrain, blur_m, "nearest")
    de = np.arange(terrain.east_m[0] + dem_resolution_m / 2, terrain.east_m[-1], dem_resolution_m)
    dn = np.arange(terrain.north_m[0] + dem_resolution_m / 2, terrain.north_m[-1], dem_resolution_m)
    dee, dnn = np.meshgrid(de, dn)
    off = np.asarray(offset_m)
    pts = np.column_stack([(dee - off[0]).ravel(), (dnn - off[1]).ravel()])
    dem_z = terrain.sample(low, pts).reshape(dee.shape) + noise_m * rng.standard_normal(dee.shape)
    return Dem(de, dn, dem_z)


def apriori_surface(terrain: Terrain, blur_m: float, cp_per_km: float, stride: int = 8) -> SplineSurface:
    """The closed-loop survey's map prior: :func:`apriori_lowpass` (reflecting edges) on every
    ``stride``-th grid node, fitted at ``cp_per_km``."""
    low = apriori_lowpass(terrain, blur_m, "reflect")[::stride, ::stride]
    return SplineSurface.fit_dem(terrain.east_m[::stride], terrain.north_m[::stride], low, cp_per_km)


def wrong_dem(
    variant: DemVariant,
    terrain: Terrain,
    blur_m: float,
    dem_resolution_m: float,
    offset_m: tuple[float, float],
    noise_m: float,
    rng: np.random.Generator,
    knot_spacing_m: float,
    feature_en_m: tuple[float, float],
) -> Dem:
    """The a-priori DEM of ``variant``: "good" is :func:`apriori_dem`; "shifted" is misregistered
    by :data:`SHIFT_M` more (north-east); "blurred" is blurred over twice ``knot_spacing_m``
    instead of ``blur_m``; "feature-missing" has the ground within :data:`FEATURE_RADIUS_M` of
    ``feature_en_m`` (east, north m) replaced by its least-squares plane, as a survey that
    missed a mound or a gully would have it. Each keeps the good DEM's cells and noise."""
    if variant == "shifted":
        extra = SHIFT_M / np.sqrt(2.0)
        return apriori_dem(
            terrain, blur_m, dem_resolution_m, (offset_m[0] + extra, offset_m[1] + extra), noise_m, rng
        )
    if variant == "blurred":
        return apriori_dem(terrain, 2.0 * knot_spacing_m, dem_resolution_m, offset_m, noise_m, rng)
    dem = apriori_dem(terrain, blur_m, dem_resolution_m, offset_m, noise_m, rng)
    if variant == "feature-missing":
        ee, nn = np.meshgrid(dem.east_m, dem.north_m)
        x, y = ee - feature_en_m[0], nn - feature_en_m[1]
        disc = (x * x + y * y <= FEATURE_RADIUS_M**2) & np.isfinite(dem.up_m)
        if disc.sum() >= 3:
            a = np.column_stack([np.ones(int(disc.sum())), x[disc], y[disc]])
            coef = np.linalg.lstsq(a, dem.up_m[disc], rcond=None)[0]
            up = dem.up_m.copy()
            up[disc] = a @ coef + noise_m * rng.standard_normal(int(disc.sum()))
            dem = Dem(dem.east_m, dem.north_m, up)
    return dem


def most_featured_point(dem: Dem, route_en_m: F64, radius_m: float = FEATURE_RADIUS_M) -> tuple[float, float]:
    """The point of the route (n, 2), east/north m, where the DEM departs most (RMS) from its
    least-squares plane within ``radius_m``: the feature a survey there depends on most."""
    ee, nn = np.meshgrid(dem.east_m, dem.north_m)
    ok = np.isfinite(dem.up_m)
    best, best_rms = (float(route_en_m[0, 0]), float(route_en_m[0, 1])), -1.0
    for e, n in route_en_m:
        x, y = ee - e, nn - n
        disc = ok & (x * x + y * y <= radius_m**2)
        if disc.sum() < 6:
            continue
        a = np.column_stack([np.ones(int(disc.sum())), x[disc], y[disc]])
        res = dem.up_m[disc] - a @ np.linalg.lstsq(a, dem.up_m[disc], rcond=None)[0]
        rms = float(np.sqrt(np.mean(res * res)))
        if rms > best_rms:
            best, best_rms = (float(e), float(n)), rms
    return best
