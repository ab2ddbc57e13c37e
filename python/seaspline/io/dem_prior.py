"""Prior heights for the unbounded map's new tiles from an a-priori DEM file, read window by
window: for each block of lattice control points the DEM cells under the block plus a margin
are read (:func:`seaspline.io.dem.read_dem_window`) and fitted on the lattice's own knots
(``seaspline._core.fit_lattice_heights``), so a 10 km DEM is never loaded whole."""

from __future__ import annotations

import os
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from seaspline._core import FitError, SplineSurface, fit_lattice_heights
from seaspline.io.dem import read_dem_window

F64 = NDArray[np.float64]


class LatticeBlock(NamedTuple):
    """Lattice indices ``ii``, ``jj`` (n,) of requested points and their bounding block: first
    index (i0, j0) and size (ni, nj)."""

    ii: NDArray[np.int64]
    jj: NDArray[np.int64]
    i0: int
    j0: int
    ni: int
    nj: int

    def box_m(
        self, spacing_m: float, origin_en: tuple[float, float], pad_m: float
    ) -> tuple[float, float, float, float]:
        """(east0, north0, east1, north1), m: the block's control points plus ``pad_m`` around."""
        return (
            origin_en[0] + self.i0 * spacing_m - pad_m,
            origin_en[1] + self.j0 * spacing_m - pad_m,
            origin_en[0] + (self.i0 + self.ni - 1) * spacing_m + pad_m,
            origin_en[1] + (self.j0 + self.nj - 1) * spacing_m + pad_m,
        )


def lattice_block(
    east_m: ArrayLike, north_m: ArrayLike, spacing_m: float, origin_en: tuple[float, float]
) -> LatticeBlock:
    """The lattice points at ``east_m``, ``north_m`` (n,), m, as indices and their block."""
    e = np.asarray(east_m, dtype=float)
    n = np.asarray(north_m, dtype=float)
    ii = np.rint((e - origin_en[0]) / spacing_m).astype(np.int64)
    jj = np.rint((n - origin_en[1]) / spacing_m).astype(np.int64)
    if ii.size == 0:
        return LatticeBlock(ii, jj, 0, 0, 0, 0)
    i0, j0 = int(ii.min()), int(jj.min())
    return LatticeBlock(ii, jj, i0, j0, int(ii.max()) - i0 + 1, int(jj.max()) - j0 + 1)


class DemPrior:
    """``prior(east_m, north_m) -> up_m`` for ``SplineTerrainMap`` from the DEM at ``path``.

    Parameters
    ----------
    path : path of any GDAL raster in a projected CRS (metres), elevation up (or depths with
        ``depth_positive``).
    spacing_m, origin_en : the map's lattice (control-point spacing, m; east, north of
        control point (0, 0), m).
    margin_cp : extra control points fitted on each side of a block (the fit's clamped ends
        fall there).
    smoothing : the fit's curvature penalty (as ``SplineSurface.fit_dem``).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        spacing_m: float,
        origin_en: tuple[float, float],
        margin_cp: int = 4,
        smoothing: float = 1e-4,
        depth_positive: bool = False,
    ) -> None:
        self.path = Path(path)
        self.spacing_m, self.origin_en = spacing_m, origin_en
        self.margin_cp, self.smoothing, self.depth_positive = margin_cp, smoothing, depth_positive
        #: Blocks fitted so far (for progress and tests).
        self.blocks_read = 0

    def __call__(self, east_m: ArrayLike, north_m: ArrayLike) -> F64:
        """Prior heights (n,), m, of the lattice control points at ``east_m``, ``north_m``
        (n,), m; NaN where the DEM has no data."""
        block = lattice_block(east_m, north_m, self.spacing_m, self.origin_en)
        out = np.full(block.ii.shape, np.nan)
        if block.ii.size == 0:
            return out
        h = self.spacing_m
        ii, jj, i0, j0, ni, nj = block
        box = block.box_m(h, self.origin_en, (self.margin_cp + 3) * h)
        dem = read_dem_window(self.path, box, self.depth_positive)
        if dem is None:
            return out
        try:
            z = fit_lattice_heights(
                dem.east_m,
                dem.north_m,
                dem.up_m,
                h,
                self.origin_en,
                (i0, j0, ni, nj),
                self.margin_cp,
                self.smoothing,
            )
        except FitError:
            # A block at the DEM's edge may hold fewer cells than a fit takes (4 in its box):
            # no data there, as beyond the edge.
            return out
        self.blocks_read += 1
        out[:] = z[jj - j0, ii - i0]
        return out


class SurfacePrior:
    """``prior(east_m, north_m) -> up_m`` for ``SplineTerrainMap`` from an existing height-field
    spline (e.g. a DEM already fitted as a ``SplineSurface``): the surface is sampled at a
    quarter of the lattice spacing over each block plus a margin and fitted on the lattice's
    knots; NaN outside the surface's extent.

    ``surface`` must be a height field whose east/north are affine in (u, v) (a
    ``fit_dem``/``fit_points`` surface: control points at the Greville abscissae).
    """

    def __init__(
        self, surface: SplineSurface, spacing_m: float, origin_en: tuple[float, float], margin_cp: int = 4
    ) -> None:
        self.surface, self.spacing_m, self.origin_en, self.margin_cp = (
            surface,
            spacing_m,
            origin_en,
            margin_cp,
        )
        cp = surface.control_points
        (u0, u1), (v0, v1) = surface.domain
        self.e0, self.e1 = float(cp[0, 0, 0]), float(cp[-1, 0, 0])
        self.n0, self.n1 = float(cp[0, 0, 1]), float(cp[0, -1, 1])
        self.u0, self.u1, self.v0, self.v1 = u0, u1, v0, v1

    def __call__(self, east_m: ArrayLike, north_m: ArrayLike) -> F64:
        """Prior heights (n,), m, at the lattice points ``east_m``, ``north_m`` (n,), m."""
        block = lattice_block(east_m, north_m, self.spacing_m, self.origin_en)
        out = np.full(block.ii.shape, np.nan)
        if block.ii.size == 0:
            return out
        h = self.spacing_m
        ii, jj, i0, j0, ni, nj = block
        e0, n0, e1, n1 = block.box_m(h, self.origin_en, (self.margin_cp + 3) * h)
        xs = np.arange(e0, e1, h / 4)
        ys = np.arange(n0, n1, h / 4)
        xs = xs[(xs >= self.e0) & (xs <= self.e1)]
        ys = ys[(ys >= self.n0) & (ys <= self.n1)]
        if len(xs) < 2 or len(ys) < 2:
            return out
        uu = self.u0 + (xs - self.e0) / (self.e1 - self.e0) * (self.u1 - self.u0)
        vv = self.v0 + (ys - self.n0) / (self.n1 - self.n0) * (self.v1 - self.v0)
        gu, gv = np.meshgrid(uu, vv)
        up = self.surface.evaluate(np.column_stack([gu.ravel(), gv.ravel()]))[:, 2].reshape(gu.shape)
        z = fit_lattice_heights(xs, ys, up, h, self.origin_en, (i0, j0, ni, nj), self.margin_cp, 1e-6)
        out[:] = z[jj - j0, ii - i0]
        return out
