"""The batch ray update through the bindings: a 64-ray ping against the core's sequential
update, the textbook batch Kalman form at the rays' own linearisation (scipy's basis), per-ray
sigma, gating, and the input errors of the filter and the map."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray
from scipy.interpolate import BSpline

import seaspline

F64 = NDArray[np.float64]
RS, PS = 0.05, 0.3


def prior(n: int = 8, width_m: float = 80.0) -> seaspline.SplineSurface:
    t = seaspline.clamped_uniform_knots(n, 3)
    g = seaspline.greville_abscissae(t, 3)
    cp = np.zeros((n, n, 3))
    cp[:, :, 0] = width_m * g[:, None]
    cp[:, :, 1] = width_m * g[None, :]
    cp[:, :, 2] = -30 + 0.1 * cp[:, :, 0] - 0.05 * cp[:, :, 1]
    return seaspline.SplineSurface(t, t, cp)


def new_filter(**overrides: float | str) -> seaspline.SplineTerrainFilter:
    settings: dict[str, float | str] = {
        "sigma_xy_m": 0.3,
        "sigma_z_m": 1.5,
        "sigma_bias_m": 0.5,
        "range_sigma_m": RS,
        "position_sigma_m": PS,
        "prior_correlation_spacings": 1.2,
    }
    settings.update(overrides)
    return seaspline.SplineTerrainFilter(prior(), **settings)  # type: ignore[arg-type]


def truth(e: F64, n: F64) -> F64:
    """The prior's plane 0.3 m lower, with a 0.2 m wave."""
    return np.asarray(-30.3 + 0.1 * e - 0.05 * n + 0.2 * np.cos(e / 7.0))


def swath(origin: F64, k: int, swath_deg: float = 120.0) -> tuple[F64, F64]:
    """``k`` rays fanned across track (east-up plane), their ranges to ``truth`` (bisection)."""
    a = np.radians((-0.5 + (np.arange(k) + 0.5) / k) * swath_deg)
    d = np.column_stack([np.sin(a), 0.05 * np.cos(a), -np.cos(a)])
    d /= np.linalg.norm(d, axis=1)[:, None]
    lo, hi = np.zeros(k), np.full(k, 200.0)
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        p = origin + mid[:, None] * d
        above = p[:, 2] - truth(p[:, 0], p[:, 1]) > 0
        lo, hi = np.where(above, mid, lo), np.where(above, hi, mid)
    return d, 0.5 * (lo + hi)


# 10 m above the prior at (40, 38) (its height there is -27.9 m).
ORIGIN = np.array([40.0, 38.0, -27.9 + 10.0])


def test_a_64_ray_ping_agrees_with_the_sequential_update() -> None:
    dirs, ranges = swath(ORIGIN, 64)
    seq, batch = new_filter(), new_filter()
    x0, p0 = seq.state(), seq.covariance()
    rs = seq.update(ORIGIN, dirs, ranges)
    rb = batch.update_rays_batch(ORIGIN, dirs, ranges)
    assert (rb.status == seaspline.BEAM_USED).all()
    np.testing.assert_array_equal(rs.status, rb.status)
    assert seq.stats == batch.stats
    # Not equal: the sequential update projects each ray onto the surface the previous one
    # left. The heights (z states) and the covariance differ by a small fraction of what the
    # ping changed; the horizontal states and B, which a swath barely observes, trade places
    # (B east differs by 3 cm, the control points' east by 9 mm), so the two surfaces are
    # compared where the rays hit: their distances from the hits agree to millimetres.
    n_cp = (len(x0) - 3) // 3
    z = slice(2 * n_cp, 3 * n_cp)
    moved = np.abs(seq.state() - x0)[z].max()
    shrunk = np.abs(seq.covariance() - p0).max()
    assert moved > 0.3 and shrunk > 1.0
    assert np.abs(batch.state() - seq.state())[z].max() < 0.02 * moved
    assert np.abs(batch.covariance() - seq.covariance()).max() < 0.02 * shrunk
    hits = ORIGIN + ranges[:, None] * dirs
    ds = seq.surface.project(hits).distance_m
    db = batch.surface.project(hits).distance_m
    assert np.abs(ds).max() < 0.1 and np.median(np.abs(ds)) < 0.03
    assert np.abs(db - ds).max() < 2e-3 and np.median(np.abs(db - ds)) < 5e-4
    # The first ray's report: the batch projected it onto the prior, as the sequential did.
    np.testing.assert_allclose(rb.uv[0], rs.uv[0], atol=1e-12)
    np.testing.assert_allclose(rb.nis[0], rs.nis[0], rtol=1e-9)
    # Exactly symmetric, PSD to rounding.
    p = batch.covariance()
    np.testing.assert_array_equal(p, p.T)
    w = np.linalg.eigvalsh(p)
    assert w.min() > -1e-12 * w.max()


def c_rows(s: seaspline.SplineSurface, uv: F64, normals: F64) -> F64:
    """Paper eq. 6 along each normal: n^T C (k, N), scipy's basis; vec stacks u fastest."""
    nu, nv = s.shape
    n_cp = nu * nv
    bu = BSpline.design_matrix(uv[:, 0], s.knots_u, 3).toarray()
    bv = BSpline.design_matrix(uv[:, 1], s.knots_v, 3).toarray()
    basis = np.einsum("ki,kj->kji", bu, bv).reshape(len(uv), n_cp)  # index i + nu * j
    rows = np.zeros((len(uv), 3 * n_cp + 3))
    for d in range(3):
        rows[:, d * n_cp : (d + 1) * n_cp] = normals[:, d : d + 1] * basis
        rows[:, 3 * n_cp + d] = normals[:, d]
    return rows


def test_the_batch_is_the_textbook_batch_kalman_update_at_its_linearisation() -> None:
    # Per-ray sigmas (NaN: the setting's), one ray gated out: against K = P H^T (H P H^T + R)^-1
    # with H from scipy at the (u, v) the batch reports.
    rng = np.random.default_rng(3)
    dirs, ranges = swath(ORIGIN, 64)
    ranges[17] -= 5.0  # a fish
    sigma = rng.uniform(0.02, 0.3, 64)
    sigma[::5] = np.nan
    f = new_filter(sigma_z_m=0.4)
    s, x, p = f.surface, f.state(), f.covariance()
    rep = f.update_rays_batch(ORIGIN, dirs, ranges, sigma)
    assert rep.status[17] == seaspline.BEAM_REJECTED
    assert (np.delete(rep.status, 17) == seaspline.BEAM_USED).all()
    used = rep.status == seaspline.BEAM_USED
    uv = rep.uv[used]
    nrm = s.normals(uv)
    h = c_rows(s, uv, nrm)
    y = np.einsum("kd,kd->k", nrm, rep.innovation[used])
    rs = np.where(np.isnan(sigma), RS, sigma)[used]
    d = dirs[used]
    noise = rs**2 * np.einsum("kd,kd->k", nrm, d) ** 2 + PS**2
    gain = p @ h.T @ np.linalg.inv(h @ p @ h.T + np.diag(noise))
    np.testing.assert_allclose(f.state(), x + gain @ y, rtol=0, atol=1e-9)
    np.testing.assert_allclose(f.covariance(), p - gain @ h @ p, rtol=0, atol=1e-9)
    # The gate read the prior: NIS of the fish against n^T (C P C^T + Sigma) n.
    hf = c_rows(s, rep.uv[17:18], s.normals(rep.uv[17:18]))[0]
    yf = s.normals(rep.uv[17:18])[0] @ rep.innovation[17]
    var = hf @ p @ hf + sigma[17] ** 2 * (s.normals(rep.uv[17:18])[0] @ dirs[17]) ** 2 + PS**2
    np.testing.assert_allclose(rep.nis[17], yf**2 / var, rtol=1e-9)


def test_the_map_batch_follows_the_rays_and_reports_each() -> None:
    m = seaspline.SplineTerrainMap(10.0, (0.0, 0.0), 12, sigma_z_m=2.0, plane_point=[0.0, 0.0, -30.0])
    origin = np.array([300.0, 0.0, -20.0])
    k = 64
    a = np.radians((-0.5 + (np.arange(k) + 0.5) / k) * 120.0)
    dirs = np.column_stack([np.zeros(k), np.sin(a), -np.cos(a)])
    ranges = 10.0 / np.cos(a)
    ranges[3] = np.nan
    rep = m.update_rays_batch(origin, dirs, ranges)
    assert m.map_stats["window_moves"] == 1
    assert rep.status[3] == seaspline.BEAM_SKIPPED
    assert (np.delete(rep.status, 3) == seaspline.BEAM_USED).all()
    assert m.stats["used"] == k - 1 and m.stats["skipped"] == 1
    z, _ = m.height(np.array([300.0]), np.array([0.0]))
    assert abs(z[0] + 30.0) < 0.05


@pytest.mark.parametrize("target", ["filter", "map"])
def test_bad_rays_raise_with_the_argument_and_value(target: str) -> None:
    f: seaspline.SplineTerrainFilter | seaspline.SplineTerrainMap
    if target == "filter":
        f = new_filter()
    else:
        f = seaspline.SplineTerrainMap(10.0, (0.0, 0.0), 12, plane_point=[0.0, 0.0, -30.0])
    dirs, ranges = swath(ORIGIN, 8)
    with pytest.raises(
        seaspline.InvalidInputError, match=r"ranges_m: ranges_m must have one entry per ray \(8 rays\), got 7"
    ):
        f.update_rays_batch(ORIGIN, dirs, ranges[:7])
    with pytest.raises(
        seaspline.InvalidInputError, match=r"sigma_m: sigma_m must have one entry per ray \(8 rays\), got 2"
    ):
        f.update_rays_batch(ORIGIN, dirs, ranges, [0.1, 0.1])
    with pytest.raises(seaspline.InvalidInputError, match=r"sigma_m: sigma_m\[4\] is not finite \(inf\)"):
        f.update_rays_batch(ORIGIN, dirs, ranges, np.where(np.arange(8) == 4, np.inf, 0.1))
    with pytest.raises(seaspline.InvalidInputError, match="origin: row 0 has a non-finite value"):
        f.update_rays_batch([40.0, np.nan, -20.0], dirs, ranges)
    bad = dirs.copy()
    bad[5, 2] = np.nan
    with pytest.raises(seaspline.InvalidInputError, match="directions: row 5 has a non-finite value"):
        f.update_rays_batch(ORIGIN, bad, ranges)
    with pytest.raises(seaspline.InvalidInputError, match=r"directions: expected shape \(n, 3\)"):
        f.update_rays_batch(ORIGIN, dirs[:, :2], ranges)
    assert f.stats["used"] == 0 and f.stats["skipped"] == 0
