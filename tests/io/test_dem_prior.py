"""The unbounded map's DEM prior: windowed reads of a GeoTIFF written by rasterio, fitted on
the lattice's knots; compared with the DEM's own function and with the dense DEM fit."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

import seaspline
from seaspline.io.dem import Dem, read_dem, read_dem_window, write_dem
from seaspline.io.dem_prior import DemPrior

F64 = NDArray[np.float64]


def terrain(e: F64, n: F64) -> F64:
    x, y = e - 300_000.0, n - 4_100_000.0
    return np.asarray(-50.0 + 0.05 * x - 0.03 * y + 2.0 * np.sin(x / 60.0) * np.cos(y / 45.0))


def write_test_dem(path: Path) -> Dem:
    east = np.arange(300_000.0, 302_000.0, 2.0) + 1.0
    north = np.arange(4_100_000.0, 4_101_500.0, 2.0) + 1.0
    dem = Dem(east, north, terrain(east[None, :], north[:, None]), "EPSG:32610")
    write_dem(dem, path)
    return dem


def test_windowed_read_returns_only_the_cells_asked_for(tmp_path: Path) -> None:
    write_test_dem(tmp_path / "dem.tif")
    full = read_dem(tmp_path / "dem.tif")
    part = read_dem_window(tmp_path / "dem.tif", (300_500.0, 4_100_400.0, 300_600.0, 4_100_450.0))
    assert part is not None and part.crs == full.crs
    assert 50 <= part.east_m.size <= 53 and 25 <= part.north_m.size <= 28
    assert part.east_m.min() < 300_500.0 < 300_600.0 < part.east_m.max()
    np.testing.assert_allclose(part.up_m, terrain(part.east_m[None, :], part.north_m[:, None]))
    assert read_dem_window(tmp_path / "dem.tif", (0.0, 0.0, 10.0, 10.0)) is None


def test_a_map_with_a_dem_prior_starts_on_the_dem(tmp_path: Path) -> None:
    write_test_dem(tmp_path / "dem.tif")
    origin = (301_000.0, 4_100_700.0)
    prior = DemPrior(tmp_path / "dem.tif", 10.0, origin)
    m = seaspline.SplineTerrainMap(10.0, origin, 12, prior=prior, plane_point=[*origin, -50.0])
    assert prior.blocks_read >= 1
    # Inside the DEM and away from its edges the prior surface follows the DEM to centimetres
    # (the fit smooths relief finer than the 10 m knots).
    rng = np.random.default_rng(1)
    e = rng.uniform(300_700.0, 301_300.0, 200)
    n = rng.uniform(4_100_400.0, 4_101_000.0, 200)
    z, sigma = m.height(e, n)
    assert np.all(np.isfinite(z)), "tiles around the start exist"
    assert np.max(np.abs(z - terrain(e, n))) < 0.05
    # The dense DEM fit of the same region agrees to the same order.
    full = read_dem(tmp_path / "dem.tif")
    dense = seaspline.SplineSurface.fit_dem(
        full.east_m, full.north_m, full.up_m, 100.0, site_box=[300_600.0, 4_100_300.0, 301_400.0, 4_101_100.0]
    )
    down = np.tile([0.0, 0.0, -1.0], (200, 1))
    hit = dense.intersect(np.column_stack([e, n, terrain(e, n) + 50.0]), down)
    assert np.max(np.abs(hit.point[:, 2] - z)) < 0.1
    np.testing.assert_array_less(sigma, 2.5)


def test_points_beyond_the_dem_get_nan_and_the_map_falls_back(tmp_path: Path) -> None:
    write_test_dem(tmp_path / "dem.tif")
    prior = DemPrior(tmp_path / "dem.tif", 10.0, (0.0, 0.0))
    z = prior(np.array([301_000.0, 310_000.0]), np.array([4_100_700.0, 4_100_700.0]))
    assert np.isfinite(z[0]) and np.isnan(z[1])
    assert abs(z[0] - float(terrain(np.array(301_000.0), np.array(4_100_700.0)))) < 0.05
