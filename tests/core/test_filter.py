"""The spline Kalman filter: literal agreement with paper eqs. 7-9, statistical
consistency (NEES/NIS), bias recovery, gating, long-run covariance health, resume."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import BSpline
from scipy.stats import chi2

import seaspline
from seaspline.errors import FilterFileError
from seaspline.io.filter_file import load_filter, save_filter
from seaspline.settings import FilterSettings


def plane_map(
    n: int = 5, width_m: float = 50.0, relief: float = 0.0, seed: int = 0
) -> seaspline.SplineSurface:
    t = seaspline.clamped_uniform_knots(n, 3)
    g = seaspline.greville_abscissae(t, 3)
    cp = np.zeros((n, n, 3))
    cp[:, :, 0] = width_m * g[:, None]
    cp[:, :, 1] = width_m * g[None, :]
    rng = np.random.default_rng(seed)
    cp[:, :, 2] = -30 + 0.15 * cp[:, :, 0] - 0.1 * cp[:, :, 1] + relief * rng.standard_normal((n, n))
    return seaspline.SplineSurface(t, t, cp)


def dense_c(s: seaspline.SplineSurface, uv: np.ndarray) -> np.ndarray:
    """Paper eq. 6: C (3, N) from scipy's basis at (u, v); vec stacks columns (u fastest)."""
    nu, nv = s.shape
    bu = BSpline.design_matrix(np.array([uv[0]]), s.knots_u, 3).toarray()[0]
    bv = BSpline.design_matrix(np.array([uv[1]]), s.knots_v, 3).toarray()[0]
    ci = np.outer(bu, bv).ravel(order="F")  # vec(N_u N_v^T)
    n_cp = nu * nv
    c = np.zeros((3, 3 * n_cp + 3))
    for d in range(3):
        c[d, d * n_cp : (d + 1) * n_cp] = ci
        c[d, 3 * n_cp + d] = 1.0
    return c


def beams(tilt_deg: float = 30.0) -> np.ndarray:
    az = np.radians([45.0, 135.0, 225.0, 315.0])
    t = np.radians(tilt_deg)
    return np.column_stack([np.sin(t) * np.sin(az), np.sin(t) * np.cos(az), -np.full(4, np.cos(t))])


@pytest.mark.parametrize(
    ("model", "pv"), [("point", None), ("normal", None), ("normal", 0.04), ("point", 0.04)]
)
def test_matches_paper_equations_literally(model: str, pv: float | None) -> None:
    rng = np.random.default_rng(7)
    s = plane_map(relief=1.0)
    rs, ps = 0.05, 0.3
    f = seaspline.SplineTerrainFilter(
        s,
        sigma_xy_m=0.3,
        sigma_z_m=1.5,
        sigma_bias_m=0.7,
        range_sigma_m=rs,
        position_sigma_m=ps,
        gate_chi2=1e12,
        prior_correlation_spacings=1.2,
        model=model,
        vertical_sigma_m=pv,
    )
    x, p = f.state(), f.covariance()
    for _ in range(200):
        pos = np.array([rng.uniform(10, 40), rng.uniform(10, 40), -20.0 + rng.uniform(0, 5)])
        d = rng.normal(size=3) * [0.4, 0.4, 0.0] + [0, 0, -1]
        d /= np.linalg.norm(d)
        before = f.surface
        rng_m = rng.uniform(3, 20)
        rep = f.update(pos, d[None, :], [rng_m])
        if rep.status[0] != seaspline.BEAM_USED:
            continue
        uv = rep.uv[0]
        c = dense_c(before, uv)
        r = pos + rng_m * d
        sig_eps = rs**2 * np.outer(d, d) + np.diag([ps, ps, ps if pv is None else pv]) ** 2
        if model == "normal":
            n = before.normals(uv[None, :])[0]
            c, r, sig_eps = n @ c, np.array([n @ r]), np.array([[n @ sig_eps @ n]])
            c = c[None, :]
        sig_r = c @ p @ c.T + sig_eps  # eq. 7
        gain = p @ c.T @ np.linalg.inv(sig_r)
        x = x + gain @ (r - c @ x)  # eq. 8
        p = p - gain @ c @ p  # eq. 9
        scale = np.abs(p).max()
        np.testing.assert_allclose(f.state(), x, rtol=0, atol=1e-9 * np.abs(x).max())
        np.testing.assert_allclose(f.covariance(), p, rtol=0, atol=1e-9 * scale)


def simulate_ping(
    truth: seaspline.SplineSurface,
    pos: np.ndarray,
    dirs: np.ndarray,
    rs: float,
    ps: float,
    rng: np.random.Generator,
    pv: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Exact model noise: R = (p + diag(ps, ps, pv) n3) + (r + rs n1) d."""
    hit = truth.intersect(np.repeat(pos[None, :], len(dirs), 0), dirs, max_range_m=100.0)
    ranges = hit.range_m + rs * rng.standard_normal(len(dirs))
    sigma = np.array([ps, ps, ps if pv is None else pv])
    return pos + sigma * rng.standard_normal(3), ranges


def lawnmower(n: int, width_m: float, z: float) -> np.ndarray:
    t = np.linspace(0, 1, n)
    east = 0.15 * width_m + 0.7 * width_m * (0.5 - 0.5 * np.cos(2 * np.pi * 3 * t))
    north = 0.15 * width_m + 0.7 * width_m * t
    return np.column_stack([east, north, np.full(n, z)])


@pytest.mark.parametrize(("ps", "pv"), [(0.1, None), (0.3, 0.02)])
def test_nees_and_nis_are_consistent(ps: float, pv: float | None) -> None:
    # Isotropic position noise, and the usual vehicle case: metres of navigation error
    # horizontally, centimetres of depth-sensor error vertically.
    rng = np.random.default_rng(11)
    prior = plane_map(n=6, width_m=60.0)
    cfg = FilterSettings(
        sigma_xy_m=0.2,
        sigma_z_m=0.6,
        sigma_bias_m=0.4,
        range_sigma_m=0.05,
        position_sigma_m=ps,
        vertical_sigma_m=pv,
        gate_chi2=1e9,
        prior_correlation_spacings=1.5,
    )
    f0 = seaspline.SplineTerrainFilter(prior, cfg)
    x0, p0 = f0.state(), f0.covariance()
    w, q = np.linalg.eigh(p0)
    root = q * np.sqrt(np.clip(w, 0, None))
    runs, n_state = 25, len(x0)
    checkpoints = [0, 30, 120]
    nees = np.zeros((runs, len(checkpoints)))
    nis: list[float] = []
    dirs = beams()
    track = lawnmower(120, 60.0, -15.0)
    for run in range(runs):
        x_true = x0 + root @ rng.standard_normal(n_state)
        f = seaspline.SplineTerrainFilter(prior, cfg)
        n_cp = prior.shape[0] * prior.shape[1]
        b = x_true[3 * n_cp :]
        cp = np.stack([x_true[d * n_cp : (d + 1) * n_cp] + b[d] for d in range(3)], -1)
        truth = prior.with_control_points(cp.reshape(6, 6, 3).transpose(1, 0, 2))
        for i, pos in enumerate(track):
            if i in checkpoints:
                e = x_true - f.state()
                nees[run, checkpoints.index(i)] = e @ np.linalg.solve(f.covariance(), e)
            # The model's position noise is independent per beam (a per-ping common error
            # would be correlated noise the filter does not model), so feed beams singly.
            for d in dirs:
                pos_m, ranges = simulate_ping(truth, pos, d[None, :], 0.05, ps, rng, pv)
                rep = f.update(pos_m, d[None, :], ranges)
                nis.extend(rep.nis[rep.status == seaspline.BEAM_USED])
        e = x_true - f.state()
        nees[run, -1] = e @ np.linalg.solve(f.covariance(), e)
    lo, hi = chi2.ppf([0.005, 0.995], runs * n_state) / runs
    mean_nees = nees.mean(axis=0)
    print(f"mean NEES at checkpoints {mean_nees} (N = {n_state}, 99% bounds [{lo:.1f}, {hi:.1f}])")
    assert np.all((mean_nees > lo) & (mean_nees < hi)), mean_nees
    k_nis = len(nis)
    lo_nis, hi_nis = chi2.ppf([0.005, 0.995], k_nis) / k_nis
    print(f"mean NIS {np.mean(nis):.4f} over {k_nis} beams (99% bounds [{lo_nis:.4f}, {hi_nis:.4f}])")
    assert lo_nis < np.mean(nis) < hi_nis


def test_bias_is_recovered() -> None:
    rng = np.random.default_rng(3)
    prior = plane_map(n=6, width_m=60.0, relief=2.0, seed=5)
    offset = np.array([0.8, -0.6, 0.5])
    truth = prior.with_control_points(prior.control_points + offset)
    f = seaspline.SplineTerrainFilter(
        prior,
        sigma_xy_m=0.02,
        sigma_z_m=0.02,
        sigma_bias_m=2.0,
        range_sigma_m=0.05,
        position_sigma_m=0.1,
        prior_correlation_spacings=0,
    )
    dirs = beams()
    for pos in lawnmower(300, 60.0, -12.0):
        pos_m, ranges = simulate_ping(truth, pos, dirs, 0.05, 0.1, rng)
        f.update(pos_m, dirs, ranges)
    n = f.n_states
    sigma = np.sqrt(np.diag(f.covariance())[n - 3 :])
    err = f.bias - offset
    print(f"bias {f.bias}, truth {offset}, sigma {sigma}")
    assert np.all(np.abs(err) < 3 * sigma), (err, sigma)
    assert np.all(sigma < 0.3)


def test_gate_rejects_short_outliers_and_map_is_not_pulled() -> None:
    truth = plane_map(n=6, width_m=60.0, relief=0.5, seed=2)
    dirs = beams()
    track = lawnmower(200, 60.0, -12.0)
    uv = np.column_stack([np.linspace(0.25, 0.75, 50), np.linspace(0.25, 0.75, 50)])
    errors = {}
    for case, outliers, gate in [("clean", False, 16.0), ("gated", True, 16.0), ("ungated", True, 1e12)]:
        rng_noise, rng_fish = np.random.default_rng(9), np.random.default_rng(10)
        f = seaspline.SplineTerrainFilter(
            truth, sigma_z_m=1.0, range_sigma_m=0.05, position_sigma_m=0.2, gate_chi2=gate
        )
        injected = rejected = 0
        for pos in track:
            pos_m, ranges = simulate_ping(truth, pos, dirs, 0.05, 0.2, rng_noise)
            bad = (rng_fish.uniform(size=4) < 0.1) & outliers
            ranges = np.where(bad, 0.6 * ranges, ranges)  # a fish: 40% short
            rep = f.update(pos_m, dirs, ranges)
            injected += int(bad.sum())
            rejected += int((rep.status[bad] == seaspline.BEAM_REJECTED).sum())
        # Heights compared at the same east/north (the truth's x, y are affine in u, v).
        est = f.surface.evaluate(uv)
        dz = est[:, 2] - truth.evaluate(np.clip(est[:, :2] / 60.0, 0, 1))[:, 2]
        errors[case] = float(np.sqrt(np.mean(dz**2)))
        if case == "gated":
            print(f"rejected {rejected} of {injected} injected outliers")
            assert injected > 50 and rejected >= 0.95 * injected
    print(f"map RMS height error: {errors}")
    assert errors["gated"] < 1.5 * errors["clean"] + 0.01
    assert errors["ungated"] > 3 * errors["gated"]


def test_hundred_thousand_updates_keep_covariance_healthy() -> None:
    rng = np.random.default_rng(5)
    s = plane_map(n=5, width_m=40.0)
    f = seaspline.SplineTerrainFilter(
        s, bias_walk_m_per_sqrt_s=0.01, range_sigma_m=0.02, position_sigma_m=0.05
    )
    dirs = beams()
    pos = np.array([20.0, 20.0, -15.0])
    hits = s.intersect(np.repeat(pos[None, :], 4, 0), dirs).range_m
    for _ in range(25_000):
        f.predict(0.2)
        f.update(pos + rng.normal(0, 3, 3) * [1, 1, 0], dirs, hits + 0.02 * rng.standard_normal(4))
    c = f.covariance()
    assert (
        f.stats["used"] + f.stats["rejected"] + f.stats["skipped"] + f.stats["projection_failed"] == 100_000
    )
    assert np.array_equal(c, c.T)
    assert np.all(np.diag(c) > 0)
    assert np.all(np.isfinite(f.state()))


def test_resume_from_file_continues_identically(tmp_path: object) -> None:
    import pathlib

    path = pathlib.Path(str(tmp_path)) / "filter.npz"
    rng = np.random.default_rng(1)
    s = plane_map(n=5, relief=0.5)
    f = seaspline.SplineTerrainFilter(s, sigma_z_m=1.0, bias_walk_m_per_sqrt_s=0.01)
    dirs = beams()
    for pos in lawnmower(20, 50.0, -15.0):
        f.update(pos, dirs, s.intersect(np.repeat(pos[None, :], 4, 0), dirs).range_m)
    save_filter(f, path)
    g = load_filter(path)
    np.testing.assert_array_equal(g.state(), f.state())
    for pos in lawnmower(10, 50.0, -14.0):
        r = s.intersect(np.repeat(pos[None, :], 4, 0), dirs).range_m + 0.01 * rng.standard_normal(4)
        f.predict(0.2)
        g.predict(0.2)
        f.update(pos, dirs, r)
        g.update(pos, dirs, r)
    np.testing.assert_allclose(g.state(), f.state(), atol=1e-12)
    np.testing.assert_allclose(g.covariance(), f.covariance(), atol=1e-12)
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(FilterFileError, match="cannot read filter file"):
        load_filter(path)


def test_bad_input_is_named() -> None:
    s = plane_map()
    with pytest.raises(seaspline.InvalidInputError, match="sigma_z_m = -1 is out of range"):
        seaspline.SplineTerrainFilter(s, sigma_z_m=-1.0)
    with pytest.raises(seaspline.InvalidInputError, match="model"):
        seaspline.SplineTerrainFilter(s, model="plane")
    f = seaspline.SplineTerrainFilter(s)
    with pytest.raises(seaspline.InvalidInputError, match="position: row 0 has a non-finite"):
        f.update([np.nan, 0, 0], beams(), np.ones(4))
    with pytest.raises(seaspline.InvalidInputError, match="ranges_m: got 4 beam directions but 3 ranges"):
        f.update([1.0, 1.0, 0.0], beams(), np.ones(3))
    with pytest.raises(seaspline.InvalidInputError, match="dt_s"):
        f.predict(-0.1)


def test_given_covariance_replaces_the_prior() -> None:
    s = plane_map()
    f = seaspline.SplineTerrainFilter(s, sigma_z_m=1.3)
    g = seaspline.SplineTerrainFilter(s, sigma_z_m=1.3, covariance=2.0 * f.covariance())
    np.testing.assert_array_equal(g.state(), f.state())
    np.testing.assert_array_equal(g.covariance(), 2.0 * f.covariance())
    with pytest.raises(seaspline.InvalidInputError, match=r"covariance: expected shape \(78, 78\)"):
        seaspline.SplineTerrainFilter(s, covariance=np.eye(3))


@pytest.mark.parametrize("relock_pings", [0, 5])
def test_a_map_metres_off_relearns_after_a_run_of_rejections(relock_pings: int) -> None:
    # The prior says the bottom is 3 m lower than it is, and is sure of it (sigma_z 0.2 m):
    # every beam fails the gate. Without relock the map never learns (gate lock-out, seen on
    # the real river log); with it the map follows the DVL after a few pings.
    rng = np.random.default_rng(2)
    truth = plane_map(n=6, width_m=60.0)
    prior = truth.with_control_points(truth.control_points - [0.0, 0.0, 3.0])
    f = seaspline.SplineTerrainFilter(
        prior,
        sigma_xy_m=0.05,
        sigma_z_m=0.2,
        sigma_bias_m=0.01,
        range_sigma_m=0.03,
        position_sigma_m=0.05,
        relock_pings=relock_pings,
    )
    track = lawnmower(200, 60.0, -15.0)
    for pos in track:
        pos_m, ranges = simulate_ping(truth, pos, beams(), 0.03, 0.05, rng)
        f.update(pos_m, beams(), ranges)
    under = track[50:, :2]
    uv_map = f.surface.project(np.column_stack([under, np.full(len(under), -15.0)]))
    uv_true = truth.project(np.column_stack([under, np.full(len(under), -15.0)]))
    height_error = np.abs(uv_map.point[:, 2] - uv_true.point[:, 2])
    stats = f.stats
    if relock_pings == 0:
        assert stats["used"] == 0 and np.median(height_error) > 2.9
    else:
        assert stats["relocks"] >= 1 and stats["used"] > 0.9 * stats["rejected"]
        assert np.median(height_error) < 0.1, np.median(height_error)


def test_sporadic_fish_never_trigger_a_relock() -> None:
    rng = np.random.default_rng(4)
    truth = plane_map(n=6, width_m=60.0, relief=1.0, seed=2)
    f = seaspline.SplineTerrainFilter(truth, sigma_z_m=0.3, range_sigma_m=0.03, position_sigma_m=0.05)
    for i, pos in enumerate(lawnmower(300, 60.0, -15.0)):
        pos_m, ranges = simulate_ping(truth, pos, beams(), 0.03, 0.05, rng)
        if i % 3 == 0:
            ranges[i % 4] *= 0.5  # a fish in one beam of every third ping
        f.update(pos_m, beams(), ranges)
    assert f.stats["relocks"] == 0 and f.stats["rejected"] >= 95
