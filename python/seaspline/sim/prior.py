"""The a-priori map of a simulated site: the one place that turns truth terrain into what a
survey team would have before the dive (a multibeam DEM that misses the small relief).

:func:`apriori_lowpass` is the blur; :func:`apriori_dem` adds what a real DEM also has
(coarser cells, a horizontal misregistration, noise) and is written into simulated dive
folders; :func:`survey_dem` is the closed-loop survey's (registered, noise-free; what
``sim-vehicle`` writes for ``live --dem``). :func:`wrong_dem` makes the variants whose prior
is wrong where its error model says it is good (docs/decisions/16-survey-scale-plane-update.md).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import gaussian_filter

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


def apriori_lowpass(terrain: Terrain, blur_m: float) -> F64:
    """The large-scale terrain (``terrain.smooth_m`` Gaussian-blurred over ``blur_m``, the
    nearest value repeated past the edge), shaped like ``terrain.up_m``."""
    return np.asarray(gaussian_filter(terrain.smooth_m, blur_m / terrain.spacing_m, mode="nearest"))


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
    low = apriori_lowpass(terrain, blur_m)
    de = np.arange(terrain.east_m[0] + dem_resolution_m / 2, terrain.east_m[-1], dem_resolution_m)
    dn = np.arange(terrain.north_m[0] + dem_resolution_m / 2, terrain.north_m[-1], dem_resolution_m)
    dee, dnn = np.meshgrid(de, dn)
    off = np.asarray(offset_m)
    pts = np.column_stack([(dee - off[0]).ravel(), (dnn - off[1]).ravel()])
    dem_z = terrain.sample(low, pts).reshape(dee.shape) + noise_m * rng.standard_normal(dee.shape)
    return Dem(de, dn, dem_z)


def survey_dem(terrain: Terrain, blur_m: float, dem_resolution_m: float, crs: str | None = None) -> Dem:
    """The a-priori DEM of a closed-loop survey (what ``live --dem`` reads): :func:`apriori_dem`
    of ``terrain`` over ``blur_m`` at ``dem_resolution_m``, registered and noise-free, in
    ``crs`` (None: the local frame)."""
    dem = apriori_dem(terrain, blur_m, dem_resolution_m, (0.0, 0.0), 0.0, np.random.default_rng(0))
    return dataclasses.replace(dem, crs=crs)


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
