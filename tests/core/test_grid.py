"""Ray casting against height grids: analytic surfaces to 1 mm, brute force on random grids."""

from __future__ import annotations

import numpy as np
import pytest

import seaspline


def grid_of(
    f: object, spacing: float = 0.25, size: float = 40.0
) -> tuple[seaspline.HeightGrid, np.ndarray, np.ndarray]:
    e = np.arange(0.0, size + spacing / 2, spacing)
    n = np.arange(0.0, size + spacing / 2, spacing)
    ee, nn = np.meshgrid(e, n)
    return seaspline.HeightGrid(e, n, f(ee, nn)), e, n  # type: ignore[operator]


def unit_rays(rng: np.random.Generator, n: int, max_tilt_deg: float = 40.0) -> np.ndarray:
    tilt = np.radians(rng.uniform(0, max_tilt_deg, n))
    az = rng.uniform(0, 2 * np.pi, n)
    return np.column_stack([np.sin(tilt) * np.sin(az), np.sin(tilt) * np.cos(az), -np.cos(tilt)])


@pytest.mark.parametrize("a,b", [(0.0, 0.0), (0.3, -0.2), (1.0, 0.5), (-0.8, 0.0)])
def test_planes_at_angles(rng: np.random.Generator, a: float, b: float) -> None:
    g, _, _ = grid_of(lambda x, y: a * x + b * y - 20.0)
    n = 500
    o = np.column_stack([rng.uniform(15, 25, n), rng.uniform(15, 25, n), np.zeros(n)])
    o[:, 2] = a * o[:, 0] + b * o[:, 1] - 20.0 + rng.uniform(1, 6, n)
    d = unit_rays(rng, n)
    t = g.ray_cast(o, d, 100.0)
    want = (a * o[:, 0] + b * o[:, 1] - 20.0 - o[:, 2]) / (d[:, 2] - a * d[:, 0] - b * d[:, 1])
    hit_xy = o[:, :2] + want[:, None] * d[:, :2]
    inside = np.all((hit_xy >= 0) & (hit_xy <= 40), axis=1) & (want > 0)
    np.testing.assert_allclose(t[inside], want[inside], atol=1e-3)
    assert np.isnan(t[~inside]).all()


def test_paraboloid_to_a_millimetre(rng: np.random.Generator) -> None:
    def f(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return np.asarray(-10.0 + 0.01 * ((x - 20) ** 2 + (y - 20) ** 2))

    g, _, _ = grid_of(f, spacing=0.05)
    n = 300
    o = np.column_stack([rng.uniform(10, 30, n), rng.uniform(10, 30, n), np.full(n, 0.0)])
    d = unit_rays(rng, n, 30.0)
    t = g.ray_cast(o, d, 100.0)
    # Exact: o_z + t d_z = f(o + t d), a quadratic in t; smallest positive root.
    px, py = o[:, 0] - 20, o[:, 1] - 20
    qa = 0.01 * (d[:, 0] ** 2 + d[:, 1] ** 2)
    qb = 0.02 * (px * d[:, 0] + py * d[:, 1]) - d[:, 2]
    qc = -10.0 + 0.01 * (px**2 + py**2) - o[:, 2]
    disc = np.sqrt(qb**2 - 4 * qa * qc)
    roots = np.stack([(-qb - disc) / (2 * qa), (-qb + disc) / (2 * qa)])
    want = np.where(roots[0] > 0, roots[0], roots[1])
    # Bilinear cells of 5 cm approximate the paraboloid to well under a millimetre.
    np.testing.assert_allclose(t, want, atol=1e-3)


def test_random_grid_matches_brute_force_marching(rng: np.random.Generator) -> None:
    e = np.arange(0.0, 20.01, 0.5)
    n = np.arange(0.0, 20.01, 0.5)
    z = rng.normal(0, 0.5, (len(n), len(e)))
    g = seaspline.HeightGrid(e, n, z)
    m = 60
    o = np.column_stack([rng.uniform(5, 15, m), rng.uniform(5, 15, m), np.full(m, 3.0)])
    d = unit_rays(rng, m, 45.0)
    t = g.ray_cast(o, d, 30.0)
    for k in range(m):
        ts = np.arange(0, 30.0, 1e-4)
        p = o[k] + ts[:, None] * d[k]
        h = g.height(p[:, :2])
        below = np.flatnonzero(p[:, 2] <= h)
        want = ts[below[0]] if len(below) else np.nan
        if np.isnan(want):
            assert np.isnan(t[k])
        else:
            assert abs(t[k] - want) < 2e-4, (k, t[k], want)


def test_misses_and_bad_input() -> None:
    g, _, _ = grid_of(lambda x, y: 0 * x)
    o = np.array([[20.0, 20.0, 5.0]] * 3)
    d = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [1.0, 0.0, -0.01]])
    t = g.ray_cast(o, d, 4.0)
    assert np.isnan(t).all()  # up; beyond max range; leaves the grid
    with pytest.raises(seaspline.InvalidInputError, match="east_m: must be evenly spaced"):
        seaspline.HeightGrid([0.0, 1.0, 3.0], [0.0, 1.0], np.zeros((2, 3)))
    with pytest.raises(seaspline.InvalidInputError, match="up_m: height 1 is not finite"):
        seaspline.HeightGrid([0.0, 1.0], [0.0, 1.0], [[0.0, np.nan], [0.0, 0.0]])
