"""Spline-surface benchmarks against scipy (NdBSpline, design matrices) and geomdl."""

from __future__ import annotations

from functools import partial

import numpy as np
from numpy.typing import NDArray
from scipy import sparse
from scipy.interpolate import BSpline, NdBSpline
from scipy.sparse.linalg import spsolve

import seaspline
from benches._timing import machine, median_s, row

F64 = NDArray[np.float64]


def _terrain_surface(rng: np.random.Generator, n: int = 30) -> seaspline.SplineSurface:
    t = seaspline.clamped_uniform_knots(n, 3)
    g = seaspline.greville_abscissae(t, 3)
    cp = np.zeros((n, n, 3))
    cp[:, :, 0] = 500.0 * g[:, None]
    cp[:, :, 1] = 500.0 * g[None, :]
    cp[:, :, 2] = -80 + 0.2 * cp[:, :, 0] + 5.0 * rng.standard_normal((n, n))
    return seaspline.SplineSurface(t, t, cp)


def numpy_newton_projection(nd: NdBSpline, pts: F64, uv: F64, iters: int = 6) -> F64:
    """Vectorised Newton projection (eqs. 11-13) with scipy NdBSpline derivatives."""
    uv = uv.copy()
    for _ in range(iters):
        s, su, sv = nd(uv), nd(uv, nu=(1, 0)), nd(uv, nu=(0, 1))
        suu, suv, svv = nd(uv, nu=(2, 0)), nd(uv, nu=(1, 1)), nd(uv, nu=(0, 2))
        r = s - pts
        f, g = np.sum(r * su, 1), np.sum(r * sv, 1)
        j00 = np.sum(su * su, 1) + np.sum(r * suu, 1)
        j01 = np.sum(su * sv, 1) + np.sum(r * suv, 1)
        j11 = np.sum(sv * sv, 1) + np.sum(r * svv, 1)
        det = j00 * j11 - j01 * j01
        uv[:, 0] -= (j11 * f - j01 * g) / det
        uv[:, 1] -= (j00 * g - j01 * f) / det
        np.clip(uv, 0.0, 1.0, out=uv)
    return uv


def bench_evaluation(rng: np.random.Generator) -> list[str]:
    s = _terrain_surface(rng)
    nd = NdBSpline((s.knots_u, s.knots_v), s.control_points, 3)
    n = 100_000
    uv = rng.uniform(0, 1, (n, 2))
    out = [
        row(
            "evaluate S",
            median_s(lambda: s.evaluate(uv)),
            "scipy NdBSpline",
            median_s(lambda: nd(uv)),
            n,
        )
    ]

    def ours_all() -> None:
        s.derivatives(uv, normals=True)

    def scipy_all() -> None:
        for nu in [(0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2)]:
            nd(uv, nu=nu)

    t_all, t_scipy_all = median_s(ours_all), median_s(scipy_all)
    out.append(row("S + 5 derivatives + normals", t_all, "scipy NdBSpline (6x)", t_scipy_all, n))
    ratio = t_scipy_all / t_all
    verdict = "met" if ratio >= 10 else "not met"
    out.append(f"  target S + 5 derivatives + normals >= 10x scipy NdBSpline: x{ratio:.1f} ({verdict})")
    try:
        from geomdl import BSpline as GBSpline

        gs = GBSpline.Surface()
        gs.degree_u = gs.degree_v = 3
        nu_, nv_ = s.shape
        gs.set_ctrlpts(s.control_points.reshape(-1, 3).tolist(), nu_, nv_)
        gs.knotvector_u = s.knots_u.tolist()
        gs.knotvector_v = s.knots_v.tolist()
        m = 2000
        small = uv[:m].tolist()
        t_geomdl = median_s(lambda: gs.evaluate_list(small), repeat=3)
        t_ours = median_s(lambda: s.evaluate(uv[:m]))
        out.append(row("evaluate S (2000 pts)", t_ours, "geomdl", t_geomdl, m))
    except ImportError:
        out.append("geomdl not installed: skipped (pip install geomdl)")
    return out


def bench_projection(rng: np.random.Generator) -> list[str]:
    s = _terrain_surface(rng)
    nd = NdBSpline((s.knots_u, s.knots_v), s.control_points, 3)
    n = 20_000
    uv_true = rng.uniform(0.02, 0.98, (n, 2))
    pts = s.evaluate(uv_true) + np.array([0.0, 0.0, 3.0]) + rng.normal(0, 0.5, (n, 3))
    warm_uv = np.clip(uv_true + rng.normal(0, 0.002, (n, 2)), 0, 1)  # previous ping's result
    t_np = median_s(lambda: numpy_newton_projection(nd, pts, warm_uv), repeat=3)
    t_warm = median_s(lambda: s.project(pts, uv0=warm_uv))
    t_cold = median_s(lambda: s.project(pts), repeat=3)
    res = s.project(pts, uv0=warm_uv)
    ref = numpy_newton_projection(nd, pts, warm_uv)
    agree = float(np.abs(res.uv - ref).max())
    return [
        row("project, warm start", t_warm, "numpy Newton (warm)", t_np, n),
        row("project, cold start", t_cold, "numpy Newton (warm)", t_np, n),
        f"  warm: converged {res.converged.mean():.4%}, mean iterations {res.iterations.mean():.2f}, "
        f"max |uv - numpy uv| = {agree:.1e}",
    ]


def _design(x: F64, t: F64) -> sparse.csr_array:
    return BSpline.design_matrix(x, t, 3).tocsr()


def separable_numpy_fit(east: F64, north: F64, up: F64, nu: int, nv: int) -> F64:
    """Complete grid: X = (Bu^T Bu)^-1 Bu^T Z Bv (Bv^T Bv)^-1 with dense numpy solves."""
    tu, tv = seaspline.clamped_uniform_knots(nu), seaspline.clamped_uniform_knots(nv)
    bu = _design((east - east[0]) / (east[-1] - east[0]), tu)
    bv = _design((north - north[0]) / (north[-1] - north[0]), tv)
    f = (bu.T @ (bv.T @ up).T).T  # (nv, nu) = Bv^T Z^T... keep orientation simple
    au, av = (bu.T @ bu).toarray(), (bv.T @ bv).toarray()
    x = np.linalg.solve(av, np.linalg.solve(au, f.T).T)
    return np.asarray(x)


def sparse_normal_equations_fit(east: F64, north: F64, up: F64, nu: int, nv: int) -> F64:
    """Any grid: scipy sparse design matrix of the finite samples, normal equations, spsolve."""
    tu, tv = seaspline.clamped_uniform_knots(nu), seaspline.clamped_uniform_knots(nv)
    bu = _design((east - east[0]) / (east[-1] - east[0]), tu)
    bv = _design((north - north[0]) / (north[-1] - north[0]), tv)
    b = sparse.kron(bv, bu, format="csr")  # row j*nx + i, column a + nu*b
    z = up.ravel()
    ok = np.isfinite(z)
    b = b[ok]
    m = (b.T @ b).tocsc() + 1e-8 * sparse.identity(nu * nv, format="csc")
    return np.asarray(spsolve(m, b.T @ z[ok]))


def bench_fit(rng: np.random.Generator) -> list[str]:
    out = []
    east = np.linspace(0.0, 1000.0, 1001)
    north = np.linspace(0.0, 1000.0, 1001)
    ee, nn = np.meshgrid(east, north)
    up = -100 + 0.1 * ee + 10 * np.sin(ee / 90) * np.cos(nn / 70) + 0.2 * rng.standard_normal(ee.shape)
    holed = up.copy()
    holed[rng.uniform(size=up.shape) < 0.2] = np.nan
    fit = seaspline.SplineSurface.fit_dem
    for ncp in (50, 200):
        cpk = float(ncp)  # 1 km extent -> ncp control points per axis
        t_ours = median_s(partial(fit, east, north, up, cp_per_km=cpk), repeat=5)
        t_sep = median_s(partial(separable_numpy_fit, east, north, up, ncp, ncp), repeat=5)
        out.append(row(f"fit 1001^2 grid -> {ncp}^2, complete", t_ours, "separable numpy", t_sep))
        t_holed = median_s(partial(fit, east, north, holed, cp_per_km=cpk), repeat=3)
        peer = partial(sparse_normal_equations_fit, east, north, holed, ncp, ncp)
        t_sp = median_s(peer, repeat=1, min_time_s=0)
        out.append(row(f"fit 1001^2 grid -> {ncp}^2, 20% NaN", t_holed, "scipy sparse normal eq", t_sp))
    return out


def main() -> None:
    rng = np.random.default_rng(1)
    import os

    threads = os.environ.get("RAYON_NUM_THREADS", f"all ({os.cpu_count()})")
    print(f"seaspline surface benchmarks, {machine()}; seaspline batch threads: {threads}")
    print(f"{'benchmark':<44} {'seaspline':>13}  {'peer':<22} {'peer time':>13}  throughput, ratio")
    for part in (bench_evaluation, bench_projection, bench_fit):
        for line in part(rng):
            print(line, flush=True)
