"""The a-priori map of a simulated site: the one place that turns truth terrain into what a
survey team would have before the dive (a multibeam DEM that misses the small relief).

:func:`apriori_lowpass` is the blur both uses share; :func:`apriori_dem` adds what a real DEM
also has (coarser cells, a horizontal misregistration, noise) and is written into simulated
dive folders; :func:`apriori_surface` fits the blurred terrain directly as the closed-loop
survey's map prior.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import gaussian_filter

from seaspline._core import SplineSurface
from seaspline.io.dem import Dem
from seaspline.sim.terrain import Terrain

F64 = NDArray[np.float64]


def apriori_blur_m(site: str, dem_resolution_m: float) -> float:
    """Low-pass width (m) of a site's a-priori DEM: soquel-4's 1 m DEM smooths its corners
    away (paper sec. 4.1), so it is blurred over 12 m; otherwise over one DEM cell."""
    return 12.0 if site == "soquel-4" else dem_resolution_m


def apriori_lowpass(terrain: Terrain, blur_m: float, edge_mode: str = "nearest") -> F64:
    """The large-scale terrain (``terrain.smooth_m`` Gaussian-blurred over ``blur_m``), shaped
    like ``terrain.up_m``. ``edge_mode`` is scipy.ndimage's boundary rule: the dive
    simulator's DEM uses "nearest", the survey prior "reflect"; they differ only within a
    blur width of the edge (docs/decisions.md "A-priori map")."""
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
