"""The prior's own commands (seaspline.replay.baselines): the DEM plane against a plain
per-point least-squares fit (numpy lstsq over every cell, brute force) and against exact planes,
and the prior spline's normal on a planar DEM."""

from __future__ import annotations

import numpy as np

from seaspline.io.dem import Dem
from seaspline.replay.baselines import (
    MIN_PLANE_CELLS,
    dem_plane_normals,
    prior_gain_deg,
    prior_spline_normals,
)


def _plane_dem(cell_m: float, grad: tuple[float, float], descending_north: bool = True) -> Dem:
    east = np.arange(0.0, 200.0 + cell_m / 2, cell_m)
    north = np.arange(0.0, 150.0 + cell_m / 2, cell_m)
    if descending_north:  # as a GeoTIFF's rows run
        north = north[::-1]
    up = -40.0 + grad[0] * east[None, :] + grad[1] * north[:, None]
    return Dem(east, north, up)


def _normal(grad: tuple[float, float]) -> np.ndarray:
    n = np.array([-grad[0], -grad[1], 1.0])
    return np.asarray(n / np.linalg.norm(n), dtype=float)


def test_an_exact_plane_gives_its_normal_at_any_scale_with_holes(rng: np.random.Generator) -> None:
    grad = (0.21, -0.13)
    dem = _plane_dem(2.0, grad)
    dem.up_m[rng.random(dem.up_m.shape) < 0.2] = np.nan  # a fifth of the cells missing
    en = rng.uniform([20.0, 20.0], [180.0, 130.0], size=(300, 2))
    for radius_m, most in ((2.0, 0.95), (10.0, 1.0)):
        got = dem_plane_normals(dem, en, radius_m)
        ok = np.isfinite(got).all(axis=1)  # a 2 m disc can fall in a hole: no plane there
        assert ok.mean() >= most
        np.testing.assert_allclose(got[ok], np.tile(_normal(grad), (int(ok.sum()), 1)), atol=1e-9)


def test_the_dem_plane_is_the_least_squares_plane_of_the_cells_in_the_disc(rng: np.random.Generator) -> None:
    dem = _plane_dem(1.0, (0.1, 0.05))
    dem.up_m += rng.normal(0.0, 0.5, dem.up_m.shape)  # rough: the fit is not exact
    dem.up_m[rng.random(dem.up_m.shape) < 0.1] = np.nan
    en = rng.uniform([15.0, 15.0], [185.0, 135.0], size=(40, 2))
    got = dem_plane_normals(dem, en, 10.0)
    ee, nn = np.meshgrid(dem.east_m, dem.north_m)
    for k, (e, n) in enumerate(en):
        sel = ((ee - e) ** 2 + (nn - n) ** 2 <= 100.0) & np.isfinite(dem.up_m)
        a = np.column_stack([np.ones(sel.sum()), ee[sel] - e, nn[sel] - n])
        coef = np.linalg.lstsq(a, dem.up_m[sel], rcond=None)[0]
        np.testing.assert_allclose(got[k], _normal((coef[1], coef[2])), atol=1e-9)


def test_a_footprint_smaller_than_the_cells_still_fits_a_plane(rng: np.random.Generator) -> None:
    # 2 m on a 5 m DEM holds one cell; the disc grows until it holds MIN_PLANE_CELLS.
    dem = _plane_dem(5.0, (-0.3, 0.2))
    en = rng.uniform([20.0, 20.0], [180.0, 130.0], size=(100, 2))
    got = dem_plane_normals(dem, en, 2.0)
    assert MIN_PLANE_CELLS >= 3 and np.all(np.isfinite(got))
    np.testing.assert_allclose(got, np.tile(_normal((-0.3, 0.2)), (100, 1)), atol=1e-9)


def test_off_the_dem_there_is_no_prior_command() -> None:
    dem = _plane_dem(2.0, (0.1, 0.1))
    got = dem_plane_normals(dem, np.array([[-500.0, 50.0], [np.nan, 10.0], [100.0, 75.0]]), 10.0)
    assert np.isnan(got[:2]).all() and np.isfinite(got[2]).all()
    spline = prior_spline_normals(dem, 50.0, np.array([[-500.0, 50.0, -30.0], [100.0, 75.0, -20.0]]))
    assert np.isnan(spline[0]).all()
    np.testing.assert_allclose(spline[1], _normal((0.1, 0.1)), atol=1e-6)


def test_the_prior_gain_is_the_priors_median_less_the_splines() -> None:
    perp = {
        "within_10m": {
            "spline": {"median": 1.0},
            "dvl": {"median": 5.0},
            "dem_plane_10m": {"median": 0.8},
            "prior_spline": {"median": 1.5},
        }
    }
    gain = prior_gain_deg(perp)
    assert gain == {"within_10m": {"dem_plane_10m": -0.2, "prior_spline": 0.5}} or np.allclose(
        [gain["within_10m"]["dem_plane_10m"], gain["within_10m"]["prior_spline"]], [-0.2, 0.5]
    )
