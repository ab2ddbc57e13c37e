"""Filter benchmarks: per-ping latency (4 beams: projections + updates + one command)
against naive numpy eqs. 7-9 and filterpy's ``KalmanFilter.update`` in the same run, and
the memory-bandwidth bound of the covariance downdate."""

from __future__ import annotations

import statistics
import time

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import BSpline

import seaspline
from benches._timing import machine, median_s

F64 = NDArray[np.float64]
SIZES = [(10, 10), (20, 20), (40, 25), (50, 50)]  # N = 303, 1203, 3003, 7503


def _surface(nu: int, nv: int) -> seaspline.SplineSurface:
    tu, tv = seaspline.clamped_uniform_knots(nu), seaspline.clamped_uniform_knots(nv)
    gu, gv = seaspline.greville_abscissae(tu), seaspline.greville_abscissae(tv)
    cp = np.zeros((nu, nv, 3))
    cp[:, :, 0] = 500.0 * gu[:, None]
    cp[:, :, 1] = 500.0 * gv[None, :]
    cp[:, :, 2] = -100 + 0.1 * cp[:, :, 0] + 5 * np.sin(cp[:, :, 1] / 60)
    return seaspline.SplineSurface(tu, tv, cp)


def _beams() -> F64:
    az = np.radians([45.0, 135.0, 225.0, 315.0])
    t = np.radians(30.0)
    return np.column_stack([np.sin(t) * np.sin(az), np.sin(t) * np.cos(az), -np.full(4, np.cos(t))])


def _dense_c(s: seaspline.SplineSurface, uv: F64, n_cp: int) -> F64:
    bu = BSpline.design_matrix(uv[:1], s.knots_u, 3).toarray()[0]
    bv = BSpline.design_matrix(uv[1:], s.knots_v, 3).toarray()[0]
    ci = np.outer(bu, bv).ravel(order="F")
    c = np.zeros((3, 3 * n_cp + 3))
    for d in range(3):
        c[d, d * n_cp : (d + 1) * n_cp] = ci
        c[d, 3 * n_cp + d] = 1.0
    return c


def copy_bandwidth_bytes_s() -> float:
    """Read + write bandwidth of a large numpy copy (bytes moved per second)."""
    a = np.ones(64 * 1024 * 1024 // 8)
    b = np.empty_like(a)
    t = median_s(lambda: np.copyto(b, a), repeat=5)
    return 2 * a.nbytes / t


def main() -> None:
    print(f"seaspline filter benchmarks, {machine()}")
    bw = copy_bandwidth_bytes_s()
    print(f"copy bandwidth (read + write): {bw / 1e9:.1f} GB/s")
    dirs = _beams()
    rng = np.random.default_rng(0)
    header = f"{'N':>6} {'nonzero':>8} {'seaspline ping':>15} {'numpy eq.7-9':>14} {'x':>7}"
    header += f" {'numpy O(N^2)':>13} {'x':>6} {'filterpy':>12} {'x':>7}"
    print(header + f" {'bound/beam':>11} {'ours/(4 x bound)':>17}")
    for nu, nv in SIZES:
        s = _surface(nu, nv)
        f = seaspline.SplineTerrainFilter(s, sigma_z_m=2.0, prior_correlation_spacings=1.0)
        n = f.n_states
        n_cp = nu * nv
        track = np.column_stack([np.linspace(100, 400, 400), np.linspace(150, 350, 400), np.full(400, -40.0)])
        ranges = [s.intersect(np.repeat(p[None, :], 4, 0), dirs).range_m for p in track]
        # Warm up over 100 pings so the bias states have spread correlation over the whole
        # covariance (a fresh local prior has exact zeros that make the downdate cheaper).
        for k in range(100):
            f.predict(0.2)
            f.update(track[k], dirs, ranges[k])
            f.command(track[k])
        cov = f.covariance()
        dense = float(np.mean(cov != 0.0))
        samples = []
        # The track has 400 pings: 100 warm-up, then up to 300 timed.
        n_pings = 300 if n < 2000 else 60 if n < 5000 else 20
        for k in range(100, 100 + n_pings):
            t0 = time.perf_counter()
            f.predict(0.2)
            f.update(track[k], dirs, ranges[k] + 0.05 * rng.standard_normal(4))
            f.command(track[k])
            samples.append(time.perf_counter() - t0)
        ours = statistics.median(samples)
        # Naive numpy eqs. 7-9 with dense C (3, N) for the same 4 beams (no projection).
        x, p = f.state(), f.covariance()
        uvs = [
            f.surface.project(track[1] + r * d[None, :]).uv[0] for d, r in zip(dirs, ranges[1], strict=True)
        ]
        cs = [_dense_c(s, uv, n_cp) for uv in uvs]
        sig = 0.05**2 * np.eye(3) + 0.5**2 * np.eye(3)
        meas = [track[1] + r * d for d, r in zip(dirs, ranges[1], strict=True)]

        def naive(x: F64 = x, p: F64 = p, cs: list[F64] = cs, meas: list[F64] = meas, sig: F64 = sig) -> None:
            for c, r in zip(cs, meas, strict=True):
                s_r = c @ p @ c.T + sig  # eq. 7
                k_gain = p @ c.T @ np.linalg.inv(s_r)
                x = x + k_gain @ (r - c @ x)  # eq. 8
                p = p - k_gain @ c @ p  # eq. 9 as written: (K C) P is O(N^3)

        def reordered(
            x: F64 = x, p: F64 = p, cs: list[F64] = cs, meas: list[F64] = meas, sig: F64 = sig
        ) -> None:
            for c, r in zip(cs, meas, strict=True):
                pct = p @ c.T
                k_gain = pct @ np.linalg.inv(c @ pct + sig)
                x = x + k_gain @ (r - c @ x)
                p = p - k_gain @ pct.T  # O(N^2)

        t_np = median_s(naive, repeat=3 if n < 5000 else 1, min_time_s=0.0)
        t_re = median_s(reordered, repeat=3, min_time_s=0.0)
        t_fp = float("nan")
        if n <= 1300:
            try:
                from filterpy.kalman import KalmanFilter

                kf = KalmanFilter(dim_x=n, dim_z=3)

                def fp(
                    kf: KalmanFilter = kf,
                    x: F64 = x,
                    p: F64 = p,
                    cs: list[F64] = cs,
                    meas: list[F64] = meas,
                    sig: F64 = sig,
                ) -> None:
                    kf.x, kf.P, kf.R = x.copy(), p.copy(), sig
                    for c, r in zip(cs, meas, strict=True):
                        kf.update(r, H=c)

                t_fp = median_s(fp, repeat=3, min_time_s=0.0)
            except ImportError:
                pass
        bound_beam = 16.0 * n * n / bw
        print(
            f"{n:>6} {dense:>8.1%} {ours * 1e3:>12.3f} ms {t_np * 1e3:>11.1f} ms {t_np / ours:>7.1f}"
            f" {t_re * 1e3:>10.2f} ms {t_re / ours:>6.1f} {t_fp * 1e3:>9.1f} ms {t_fp / ours:>7.1f}"
            f" {bound_beam * 1e3:>8.3f} ms {ours / (4 * bound_beam):>17.2f}",
            flush=True,
        )
        if n == 303:
            p90 = float(np.percentile(samples, 90))
            verdict = "met" if ours <= 60e-6 else "not met"
            med, p90_us = ours * 1e6, p90 * 1e6
            print(f"  target N = 303 ping <= 60 us: median {med:.1f} us, p90 {p90_us:.1f} us ({verdict})")
    print("seaspline folds the 4 beams' downdates into one pass over the covariance, so a ping")
    print("moves 16 N^2 bytes once; 'bound/beam' is the memory-bandwidth bound per beam")
    print("(16 N^2 / bandwidth),")
    print("and a sequential 4-beam ping needs 4 of them. Peers time eqs. 7-9 only (no projection).")
