"""The terrain estimators a replay can run, with the same calls: the unbounded
:class:`~seaspline.SplineTerrainMap` (the default: a window that follows the vehicle over a
tiled lattice, docs/decisions/28-unbounded-map.md) or the dense
:class:`~seaspline.SplineTerrainFilter` over a site box (the paper's formulation, the
reference for small maps).

Both are built from the same inputs: the filter settings, the control-point density, and an
initialisation, either the a-priori DEM or the online plane of the first swath.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from seaspline._core import (
    Command,
    SplineSurface,
    SplineTerrainFilter,
    SplineTerrainMap,
    UpdateReport,
    plane_spline,
)
from seaspline.io.dem import Dem
from seaspline.io.dem_prior import DemPrior
from seaspline.settings import FilterSettings

F64 = NDArray[np.float64]
MapKind = Literal["unbounded", "dense"]
Box = tuple[float, float, float, float]


class _Delegating:
    """The calls both estimators answer the same way, passed to the wrapped core object."""

    core: SplineTerrainFilter | SplineTerrainMap

    def predict(self, dt_s: float) -> None:
        self.core.predict(dt_s)

    def set_bias(self, bias: ArrayLike) -> None:
        self.core.set_bias(bias)

    def update(self, position: ArrayLike, directions: ArrayLike, ranges_m: ArrayLike) -> UpdateReport:
        return self.core.update(position, directions, ranges_m)

    def update_rays(
        self, origin: ArrayLike, directions: ArrayLike, ranges_m: ArrayLike, sigma_m: ArrayLike
    ) -> UpdateReport:
        """All rays of one range-sensor ping in one batch update (per-ray sigma, m)."""
        return self.core.update_rays_batch(origin, directions, ranges_m, sigma_m)

    def command(
        self,
        position: ArrayLike,
        vehicle_heading_deg: float = 0.0,
        min_slope_deg: float = 3.0,
        footprint_radius_m: float = 0.0,
        t_s: float = math.nan,
    ) -> Command:
        return self.core.command(position, vehicle_heading_deg, min_slope_deg, footprint_radius_m, t_s)

    @property
    def stats(self) -> dict[str, int]:
        return self.core.stats

    @property
    def bias(self) -> F64:
        return self.core.bias

    @property
    def relief_sigma_m(self) -> float:
        return self.core.relief_sigma_m

    @property
    def noise_scale(self) -> float:
        return self.core.noise_scale

    def state(self) -> F64:
        return self.core.state()

    def covariance(self) -> F64:
        return self.core.covariance()


class DenseMap(_Delegating):
    """The dense filter over a site box (its surface is the whole map)."""

    def __init__(self, surface: SplineSurface, settings: FilterSettings) -> None:
        self.filter = SplineTerrainFilter(surface, settings)
        self.core = self.filter
        self.initial = surface

    @property
    def local_surface(self) -> SplineSurface:
        return self.filter.surface

    def final_surface(self, box: Box) -> SplineSurface:
        return self.filter.surface


class WindowedMap(_Delegating):
    """The unbounded map; ``make()`` rebuilds it as initialised, for the result's initial
    surface."""

    def __init__(self, make: Callable[[], SplineTerrainMap]) -> None:
        self.make = make
        self.map = make()
        self.core = self.map

    @property
    def local_surface(self) -> SplineSurface:
        return self.map.window_surface

    def final_surface(self, box: Box) -> SplineSurface:
        return self.map.surface(box)

    def initial_surface(self, box: Box) -> SplineSurface:
        """The initialisation alone over ``box`` (a fresh map, never updated)."""
        return self.make().surface(box)


def square_box(east_m: float, north_m: float, half_width_m: float) -> Box:
    """The site box of an online initialisation: a square of ``half_width_m`` around a point."""
    return (east_m - half_width_m, north_m - half_width_m, east_m + half_width_m, north_m + half_width_m)


def lattice_origin(east_m: float, north_m: float, spacing_m: float) -> tuple[float, float]:
    """The lattice origin for a dive starting at (east_m, north_m): the start rounded to the
    lattice, so control points sit on round multiples of the spacing."""
    return (round(east_m / spacing_m) * spacing_m, round(north_m / spacing_m) * spacing_m)


def _lattice(
    cp_per_km: float,
    start_en: tuple[float, float],
    origin_en: tuple[float, float] | None,
    seed: dict[str, Any] | None,
) -> tuple[float, tuple[float, float]]:
    """Spacing and origin: a seed map's own, else 1000 / cp_per_km at ``origin_en`` or the
    start rounded to the lattice."""
    if seed is not None:
        o = np.asarray(seed["origin_en"], dtype=float)
        return float(seed["spacing_m"]), (float(o[0]), float(o[1]))
    spacing = 1000.0 / cp_per_km
    return spacing, origin_en or lattice_origin(*start_en, spacing)


def _dem_plane(dem: Dem) -> tuple[F64, F64]:
    """The least-squares plane of the DEM's valid cells: (point (3,), upward unit normal (3,))."""
    ee, nn = np.meshgrid(dem.east_m, dem.north_m)
    ok = np.isfinite(dem.up_m)
    e, n, z = ee[ok], nn[ok], dem.up_m[ok]
    c = np.array([e.mean(), n.mean(), z.mean()])
    (ge, gn), *_ = np.linalg.lstsq(np.column_stack([e - c[0], n - c[1]]), z - c[2], rcond=None)
    normal = np.array([-ge, -gn, 1.0])
    return c, normal / np.linalg.norm(normal)


def dem_map(
    kind: MapKind,
    settings: FilterSettings,
    *,
    cp_per_km: float,
    dem: Dem,
    dem_file: Path,
    box: Box,
    start_en: tuple[float, float],
    window_cp: int,
    smoothing: float,
    origin_en: tuple[float, float] | None = None,
    seed: dict[str, Any] | None = None,
) -> DenseMap | WindowedMap:
    """A map initialised from the a-priori DEM: the dense filter on the DEM fit over ``box``,
    or the unbounded map whose tiles are fitted from windowed reads of ``dem_file`` (outside
    the DEM: the DEM's least-squares plane, then the window's own extrapolation)."""
    if kind == "dense":
        surface = SplineSurface.fit_dem(
            dem.east_m, dem.north_m, dem.up_m, cp_per_km, site_box=list(box), smoothing=smoothing
        )
        return DenseMap(surface, settings)
    spacing, origin = _lattice(cp_per_km, start_en, origin_en, seed)
    prior = DemPrior(dem_file, spacing, origin, smoothing=smoothing, depth_positive=dem.converted_from_depth)
    point, normal = _dem_plane(dem)

    def make() -> SplineTerrainMap:
        return SplineTerrainMap(
            spacing,
            origin,
            window_cp,
            settings,
            prior=prior,
            plane_point=point,
            plane_normal=normal,
            centre_en=start_en,
            seed=seed,
        )

    return WindowedMap(make)


def plane_map(
    kind: MapKind,
    settings: FilterSettings,
    cp_per_km: float,
    normal: F64,
    centre: F64,
    box: Box,
    start_en: tuple[float, float],
    window_cp: int,
    origin_en: tuple[float, float] | None = None,
    seed: dict[str, Any] | None = None,
) -> DenseMap | WindowedMap:
    """A map initialised online from the plane with upward ``normal`` through ``centre``:
    the dense filter on the plane spline over ``box``, or the unbounded map whose first window
    is the plane (later windows extrapolate their own estimate)."""
    if kind == "dense":
        return DenseMap(plane_spline(list(box), cp_per_km, normal, centre), settings)
    spacing, origin = _lattice(cp_per_km, start_en, origin_en, seed)

    def make() -> SplineTerrainMap:
        return SplineTerrainMap(
            spacing,
            origin,
            window_cp,
            settings,
            plane_point=centre,
            plane_normal=normal,
            centre_en=start_en,
            seed=seed,
        )

    return WindowedMap(make)
