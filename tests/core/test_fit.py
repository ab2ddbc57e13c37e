"""DEM and scattered-point fits against a dense numpy least-squares solution of the same
problem (written out from the definition in crates/seaspline-core/src/fit.rs)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import BSpline
from scipy.linalg import eigh

import seaspline


def design(x: np.ndarray, t: np.ndarray, k: int) -> np.ndarray:
    return np.asarray(BSpline.design_matrix(x, t, k).toarray())


def divided_second_difference(g: np.ndarray) -> np.ndarray:
    n = len(g)
    h2 = ((g[-1] - g[0]) / (n - 1)) ** 2
    d = np.zeros((n - 2, n))
    for k in range(n - 2):
        g0, g1, g2 = g[k : k + 3]
        d[k, k : k + 3] = [
            h2 / ((g1 - g0) * (g2 - g0)),
            -h2 / ((g1 - g0) * (g2 - g1)),
            h2 / ((g2 - g1) * (g2 - g0)),
        ]
    return d.T @ d


def dense_reference(
    east: np.ndarray, north: np.ndarray, up: np.ndarray, nu: int, nv: int, smoothing: float
) -> np.ndarray:
    """Control heights (nu, nv) by numpy lstsq on [B_obs; sqrt(P)]."""
    k = 3
    tu, tv = seaspline.clamped_uniform_knots(nu, k), seaspline.clamped_uniform_knots(nv, k)
    bu = design((east - east.min()) / np.ptp(east), tu, k)  # (nx, nu)
    bv = design((north - north.min()) / np.ptp(north), tv, k)  # (ny, nv)
    au, av = bu.T @ bu, bv.T @ bv
    ru = divided_second_difference(seaspline.greville_abscissae(tu, k))
    rv = divided_second_difference(seaspline.greville_abscissae(tv, k))
    mu = au + smoothing * np.trace(au) / np.trace(ru) * ru
    mv = av + smoothing * np.trace(av) / np.trace(rv) * rv
    # Unknown c = vec(X) with u fastest: index a + nu * b  ->  kron(v, u).
    penalty = np.kron(mv, mu) - np.kron(av, au)
    w, q = eigh(penalty)
    sqrt_p = (q * np.sqrt(np.clip(w, 0, None))).T
    # Sample (i east, j north) has design row kron(bv[j], bu[i]).
    rows, z = [], []
    for j in range(len(north)):
        for i in range(len(east)):
            if np.isfinite(up[j, i]):
                rows.append(np.kron(bv[j], bu[i]))
                z.append(up[j, i])
    a = np.vstack([np.array(rows), sqrt_p])
    rhs = np.concatenate([np.array(z), np.zeros(nu * nv)])
    c, *_ = np.linalg.lstsq(a, rhs, rcond=None)
    return np.asarray(c.reshape(nv, nu).T)


@pytest.mark.parametrize("hole_fraction", [0.0, 0.2, 0.6])
def test_fit_matches_dense_lstsq(rng: np.random.Generator, hole_fraction: float) -> None:
    east = np.linspace(500.0, 560.0, 31)
    north = np.linspace(4000.0, 3950.0, 26)  # north-down, as in most GeoTIFFs
    ee, nn = np.meshgrid(east, north)
    up = -40 + 0.1 * (ee - 500) + 2 * np.sin((nn - 3950) / 8) + 0.3 * rng.standard_normal(ee.shape)
    if hole_fraction:
        up[rng.uniform(size=up.shape) < hole_fraction] = np.nan
        up[5:15, 10:20] = np.nan  # one large hole too
    s = seaspline.SplineSurface.fit_dem(east, north, up, cp_per_km=150.0, smoothing=1e-3)
    nu, nv = s.shape
    assert (nu, nv) == (9, 8)
    want = dense_reference(east, north, up, nu, nv, 1e-3)
    np.testing.assert_allclose(s.control_points[:, :, 2], want, atol=1e-8)
    # East/north are the Greville abscissae of the grid's extent.
    g = seaspline.greville_abscissae(s.knots_u)
    np.testing.assert_allclose(s.control_points[:, 0, 0], 500 + 60 * g)


def test_fit_with_holes_recovers_smooth_terrain(rng: np.random.Generator) -> None:
    east = np.linspace(0.0, 400.0, 201)
    north = np.linspace(0.0, 300.0, 151)
    ee, nn = np.meshgrid(east, north)
    truth = -60 + 0.15 * ee - 0.05 * nn + 4 * np.sin(ee / 60) * np.cos(nn / 45)
    up = truth.copy()
    up[rng.uniform(size=up.shape) < 0.2] = np.nan
    up[40:80, 50:90] = np.nan
    s = seaspline.SplineSurface.fit_dem(east, north, up, cp_per_km=60.0)
    uv = np.column_stack([ee.ravel() / 400, nn.ravel() / 300])
    err = s.evaluate(uv)[:, 2] - truth.ravel()
    assert np.sqrt(np.mean(err**2)) < 0.1


def test_site_box_larger_than_dem_extrapolates_a_plane() -> None:
    east = np.linspace(100.0, 200.0, 51)
    north = np.linspace(100.0, 200.0, 51)
    ee, nn = np.meshgrid(east, north)
    up = 0.2 * ee - 0.1 * nn
    s = seaspline.SplineSurface.fit_dem(east, north, up, cp_per_km=80.0, site_box=[50, 50, 250, 250])
    p = s.evaluate(np.array([[0.0, 0.0], [1.0, 1.0], [0.5, 0.5]]))
    np.testing.assert_allclose(p[:, 2], 0.2 * p[:, 0] - 0.1 * p[:, 1], atol=1e-6)


def test_scattered_fit_approximates_terrain(rng: np.random.Generator) -> None:
    n = 5000
    x, y = rng.uniform(0, 200, n), rng.uniform(0, 200, n)
    z = -30 + 0.1 * x + 2 * np.sin(y / 30)
    s = seaspline.SplineSurface.fit_points(
        x, y, z + 0.05 * rng.standard_normal(n), [0, 0, 200, 200], cp_per_km=60
    )
    uv = rng.uniform(0.05, 0.95, size=(500, 2))
    p = s.evaluate(uv)
    assert np.abs(p[:, 2] - (-30 + 0.1 * p[:, 0] + 2 * np.sin(p[:, 1] / 30))).max() < 0.1
