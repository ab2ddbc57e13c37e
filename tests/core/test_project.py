"""Point projection (paper eqs. 10-14) against brute force, including edge minima."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize
from tests.surfaces import height_field_surface

import seaspline


def brute_force(s: seaspline.SplineSurface, p: np.ndarray, m: int = 161) -> tuple[float, np.ndarray]:
    """Dense parameter sampling, then bounded L-BFGS-B from the 4 best samples."""
    g = np.linspace(0, 1, m)
    uu, vv = np.meshgrid(g, g, indexing="ij")
    uv = np.column_stack([uu.ravel(), vv.ravel()])
    d = np.linalg.norm(s.evaluate(uv) - p, axis=1)
    best_d, best_uv = np.inf, uv[0]
    for k in np.argsort(d)[:4]:

        def f(x: np.ndarray) -> float:
            return float(np.sum((s.evaluate(np.clip(x, 0, 1)[None, :])[0] - p) ** 2))

        r = minimize(
            f,
            uv[k],
            method="L-BFGS-B",
            bounds=[(0, 1), (0, 1)],
            options={"ftol": 1e-15, "gtol": 1e-12},
        )
        dist = min(np.sqrt(r.fun), d[k])
        if dist < best_d:
            best_d, best_uv = dist, (r.x if np.sqrt(r.fun) <= d[k] else uv[k])
    return float(best_d), best_uv


def test_projection_matches_brute_force_above_below_and_beside(rng: np.random.Generator) -> None:
    n_conv = n_total = n_edge = 0
    for _ in range(6):
        s = height_field_surface(rng, nu=8, nv=7, width_m=100.0, relief_m=6.0)
        # Above, below, and beside (outside the footprint, closest point on an edge).
        pts = np.column_stack(
            [rng.uniform(-30, 130, 40), rng.uniform(-30, 130, 40), rng.uniform(-40, 40, 40)]
        )
        res = s.project(pts)
        n_conv += int(res.converged.sum())
        n_total += len(pts)
        for p, d, conv, uv in zip(pts, res.distance_m, res.converged, res.uv, strict=True):
            bd, buv = brute_force(s, p)
            assert conv, f"not converged for {p}"
            assert d <= bd + 1e-6, f"{p}: newton {d} > brute {bd}"
            assert d >= bd - 1e-3, f"{p}: newton {d} below brute {bd}? brute force too coarse"
            on_edge = np.isin(buv, (0.0, 1.0))
            if on_edge.any():
                n_edge += 1
                np.testing.assert_array_equal(uv[on_edge], buv[on_edge], err_msg=f"{p}: edge minimum")
    assert n_conv / n_total >= 0.999
    assert n_edge > 30, "the sample should include many boundary minima"


def test_converged_fraction_within_50_m(rng: np.random.Generator) -> None:
    s = height_field_surface(rng, nu=12, nv=12, width_m=300.0, relief_m=10.0)
    n = 20000
    pts = np.column_stack([rng.uniform(0, 300, n), rng.uniform(0, 300, n), np.zeros(n)])
    below = s.project(pts).point[:, 2]
    pts[:, 2] = below + rng.uniform(-50, 50, n)
    res = s.project(pts)
    frac = res.converged.mean()
    print(f"converged fraction within 50 m: {frac:.5f} (n = {n})")
    assert frac >= 0.999
    # Residual is along the normal at a converged interior point (eq. 11 holds).
    r = pts - res.point
    inside = (res.uv > 1e-9).all(axis=1) & (res.uv < 1 - 1e-9).all(axis=1) & (res.distance_m > 1e-6)
    _, su, sv, *_ = s.derivatives(res.uv[inside])
    dist = res.distance_m[inside]
    for tangent in (su, sv):
        cosine = np.abs(np.sum(r[inside] * tangent, axis=1)) / (np.linalg.norm(tangent, axis=1) * dist)
        assert cosine.max() < 1e-6


def test_warm_start_matches_cold_and_is_cheaper(rng: np.random.Generator) -> None:
    s = height_field_surface(rng, nu=10, nv=10, width_m=200.0, relief_m=5.0)
    track = np.column_stack([np.linspace(20, 180, 500), np.linspace(30, 170, 500), np.full(500, 40.0)])
    cold = s.project(track)
    warm = s.project(track[1:], uv0=cold.uv[:-1])
    np.testing.assert_allclose(warm.distance_m, cold.distance_m[1:], atol=1e-9)
    assert warm.iterations.mean() < cold.iterations.mean()


def test_corner_minimum() -> None:
    t = seaspline.clamped_uniform_knots(4, 3)
    g = np.array([0, 1 / 3, 2 / 3, 1.0])
    cp = np.zeros((4, 4, 3))
    cp[:, :, 0] = 10 * g[:, None]
    cp[:, :, 1] = 10 * g[None, :]
    s = seaspline.SplineSurface(t, t, cp)
    res = s.project(np.array([[-3.0, -4.0, 0.0], [12.0, 13.0, 5.0]]))
    np.testing.assert_allclose(res.uv, [[0, 0], [1, 1]])
    np.testing.assert_allclose(res.distance_m, [5.0, np.sqrt(4 + 9 + 25)])
    assert res.converged.all()


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_projection_is_no_farther_than_any_sample(seed: int) -> None:
    rng = np.random.default_rng(seed)
    s = height_field_surface(rng, nu=6, nv=6, width_m=50.0, relief_m=3.0)
    p = np.array([rng.uniform(-10, 60), rng.uniform(-10, 60), rng.uniform(-20, 20)])
    res = s.project(p[None, :])
    samples = s.evaluate(rng.uniform(0, 1, size=(2000, 2)))
    assert res.distance_m[0] <= np.linalg.norm(samples - p, axis=1).min() + 1e-9
