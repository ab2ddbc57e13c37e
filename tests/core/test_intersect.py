"""Ray/surface intersection against analytic planes and brute-force marching."""

from __future__ import annotations

import numpy as np
from tests.surfaces import height_field_surface

import seaspline


def plane_surface(a: float, b: float, c: float, width_m: float = 200.0) -> seaspline.SplineSurface:
    """z = a x + b y + c on [0, w]^2, represented exactly (Greville control points)."""
    t = seaspline.clamped_uniform_knots(6, 3)
    g = seaspline.greville_abscissae(t, 3)
    cp = np.zeros((6, 6, 3))
    cp[:, :, 0] = width_m * g[:, None]
    cp[:, :, 1] = width_m * g[None, :]
    cp[:, :, 2] = a * cp[:, :, 0] + b * cp[:, :, 1] + c
    return seaspline.SplineSurface(t, t, cp)


def test_rays_hit_inclined_planes_analytically(rng: np.random.Generator) -> None:
    for a, b in [(0.0, 0.0), (0.5, -0.3), (-1.2, 0.8), (2.0, 0.0)]:
        s = plane_surface(a, b, -30.0)
        n = 300
        o = np.column_stack([rng.uniform(60, 140, n), rng.uniform(60, 140, n), np.zeros(n)])
        o[:, 2] = a * o[:, 0] + b * o[:, 1] - 30.0 + rng.uniform(1, 20, n)
        d = rng.normal(size=(n, 3))
        d[:, 2] = -np.abs(d[:, 2]) - 0.5
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        # Analytic: o_z + t d_z = a (o_x + t d_x) + b (o_y + t d_y) - 30.
        t = (a * o[:, 0] + b * o[:, 1] - 30.0 - o[:, 2]) / (d[:, 2] - a * d[:, 0] - b * d[:, 1])
        hit_xy = o[:, :2] + t[:, None] * d[:, :2]
        inside = (t > 0) & np.all((hit_xy >= 0) & (hit_xy <= 200), axis=1)
        res = s.intersect(o, d, max_range_m=1e4)
        np.testing.assert_allclose(res.range_m[inside], t[inside], atol=1e-6)
        assert np.isnan(res.range_m[~inside]).all()
        np.testing.assert_allclose(res.point[inside], o[inside] + t[inside, None] * d[inside], atol=1e-6)


def brute_first_hit(
    s: seaspline.SplineSurface, o: np.ndarray, d: np.ndarray, width_m: float, tmax: float
) -> float:
    """March a height field (x, y affine in u, v) in 2 cm steps, then bisect the first crossing."""
    ts = np.arange(0.0, tmax, 0.02)
    xyz = o + ts[:, None] * d
    ok = np.all((xyz[:, :2] >= 0) & (xyz[:, :2] <= width_m), axis=1)
    if not ok.any():
        return float("nan")
    uv = np.clip(xyz[:, :2] / width_m, 0, 1)
    below = (xyz[:, 2] - s.evaluate(uv)[:, 2] <= 0) & ok
    idx = np.flatnonzero(below)
    if len(idx) == 0:
        return float("nan")
    k = idx[0]
    lo, hi = ts[k - 1], ts[k]
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        p = o + mid * d
        if p[2] - s.evaluate(np.clip(p[None, :2] / width_m, 0, 1))[0, 2] <= 0:
            hi = mid
        else:
            lo = mid
    return float(hi)


def test_rays_match_brute_force_on_random_terrain(rng: np.random.Generator) -> None:
    for _ in range(4):
        s = height_field_surface(rng, nu=9, nv=9, width_m=100.0, relief_m=3.0, uniform=True)
        n = 60
        o = np.column_stack([rng.uniform(20, 80, n), rng.uniform(20, 80, n), np.full(n, 25.0)])
        tilt = np.radians(rng.uniform(0, 35, n))
        az = rng.uniform(0, 2 * np.pi, n)
        d = np.column_stack([np.sin(tilt) * np.sin(az), np.sin(tilt) * np.cos(az), -np.cos(tilt)])
        res = s.intersect(o, d, max_range_m=200.0)
        for k in range(n):
            want = brute_first_hit(s, o[k], d[k], 100.0, 200.0)
            if np.isnan(want):
                assert np.isnan(res.range_m[k])
            else:
                assert abs(res.range_m[k] - want) < 1e-6, (k, res.range_m[k], want)


def test_max_range_and_upward_rays_miss() -> None:
    s = plane_surface(0.0, 0.0, -10.0)
    o = np.array([[100.0, 100.0, 0.0], [100.0, 100.0, 0.0]])
    d = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])
    res = s.intersect(o, d, max_range_m=5.0)
    assert np.isnan(res.range_m).all()
    res = s.intersect(o, d, max_range_m=50.0)
    assert np.isnan(res.range_m[0]) and abs(res.range_m[1] - 10.0) < 1e-9
