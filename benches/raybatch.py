"""Batch ray update benchmark: a 512-ray multibeam ping at the default window
(12 x 12 control points at 10 m, N = 435) through ``SplineTerrainMap.update_rays_batch``,
against the same pings through the sequential ``SplineTerrainMap.update`` (the peer, timed in
the same run on a copy of the same map); then the batch's per-ping cost against the map's
stored size (10^3 to 10^6 control points). Run from the repository root:
``python -m benches.raybatch`` (``--quick`` for a short run)."""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np
from numpy.typing import NDArray

import seaspline
from benches._timing import machine
from seaspline.settings import FilterSettings

F64 = NDArray[np.float64]
SPACING_M = 10.0
WINDOW_CP = 12
N_RAYS = 512
SWATH_DEG = 120.0
ALTITUDE_M = 10.0
STEP_M = 0.5
SETTINGS = FilterSettings(sigma_xy_m=0.3, sigma_z_m=2.0, sigma_bias_m=0.5, position_sigma_m=0.2)


def truth(e: F64, n: F64) -> F64:
    return np.asarray(-40.0 + 0.03 * e + 1.5 * np.sin(e / 37.0) * np.cos(n / 29.0))


def pings(n_pings: int, east0: float = 0.0) -> tuple[F64, F64, F64]:
    """A straight line east at ``ALTITUDE_M``: origins (n, 3), ray directions (n, k, 3) fanned
    across track over ``SWATH_DEG``, exact ranges to ``truth`` (n, k) plus 2 cm noise."""
    e = east0 + np.arange(n_pings) * STEP_M
    n = 3.0 * np.sin(e / 200.0)
    pos = np.column_stack([e, n, truth(e, n) + ALTITUDE_M])
    a = np.radians((-0.5 + (np.arange(N_RAYS) + 0.5) / N_RAYS) * SWATH_DEG)
    d = np.column_stack([np.zeros(N_RAYS), np.sin(a), -np.cos(a)])
    dirs = np.broadcast_to(d, (n_pings, N_RAYS, 3)).copy()
    lo, hi = np.zeros((n_pings, N_RAYS)), np.full((n_pings, N_RAYS), 200.0)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        hit = pos[:, None, :] + mid[..., None] * dirs
        above = hit[..., 2] - truth(hit[..., 0], hit[..., 1]) > 0
        lo, hi = np.where(above, mid, lo), np.where(above, hi, mid)
    rng = np.random.default_rng(1)
    return pos, dirs, 0.5 * (lo + hi) + 0.02 * rng.standard_normal((n_pings, N_RAYS))


def new_map(settings: FilterSettings = SETTINGS) -> seaspline.SplineTerrainMap:
    return seaspline.SplineTerrainMap(
        SPACING_M, (0.0, 0.0), WINDOW_CP, settings, plane_point=[0.0, 0.0, -40.0]
    )


def fill(m: seaspline.SplineTerrainMap, target: int) -> None:
    """Create tiles until the store holds about ``target`` control points."""
    if target > 2000:
        side = float(np.ceil(np.sqrt(target))) * SPACING_M
        m.surface((-side / 2, -side / 2, side / 2, side / 2))


def time_pings(
    m: seaspline.SplineTerrainMap, pos: F64, dirs: F64, r: F64, batch: bool
) -> tuple[list[float], list[bool], int]:
    """Per-ping wall times (s) of predict + update, whether the window moved, rays used."""
    times, moved = [], []
    last = m.map_stats["window_moves"]
    used0 = m.stats["used"]
    for k in range(len(pos)):
        t0 = time.perf_counter()
        m.predict(0.2)
        if batch:
            m.update_rays_batch(pos[k], dirs[k], r[k])
        else:
            m.update(pos[k], dirs[k], r[k])
        times.append(time.perf_counter() - t0)
        now = m.map_stats["window_moves"]
        moved.append(now != last)
        last = now
    return times, moved, m.stats["used"] - used0


def ms(xs: list[float], q: float) -> float:
    return float(np.percentile(xs, q)) * 1e3


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m benches.raybatch", description=__doc__)
    parser.add_argument("--quick", action="store_true", help="fewer pings")
    args = parser.parse_args(argv)
    n_batch, n_seq, n_store = (100, 10, 60) if args.quick else (800, 40, 400)
    print(f"seaspline batch ray update benchmark, {machine()}")
    swath_m = 2 * ALTITUDE_M * np.tan(np.radians(SWATH_DEG / 2))
    print(
        f"window {WINDOW_CP} x {WINDOW_CP} at {SPACING_M:g} m (N = {3 * WINDOW_CP**2 + 3}), {N_RAYS} rays"
        f" over {SWATH_DEG:g} deg from {ALTITUDE_M:g} m ({swath_m:.0f} m swath), {STEP_M:g} m per ping"
    )
    warm = 50
    pos, dirs, r = pings(warm + max(n_batch, n_seq))
    m = new_map()
    time_pings(m, pos[:warm], dirs[:warm], r[:warm], batch=True)
    # The peer: the sequential update on a copy of the warmed-up map, the same pings (two
    # untimed pings first: the copy's beams have no warm starts yet).
    peer = seaspline.SplineTerrainMap.from_snapshot(m.snapshot())
    copy = seaspline.SplineTerrainMap.from_snapshot(m.snapshot())
    time_pings(peer, pos[warm - 2 : warm], dirs[warm - 2 : warm], r[warm - 2 : warm], batch=False)
    time_pings(copy, pos[warm - 2 : warm], dirs[warm - 2 : warm], r[warm - 2 : warm], batch=True)
    sl = slice(warm, warm + n_seq)
    ts, _, used_s = time_pings(peer, pos[sl], dirs[sl], r[sl], batch=False)
    tc, _, used_c = time_pings(copy, pos[sl], dirs[sl], r[sl], batch=True)
    sl = slice(warm, warm + n_batch)
    tb, mv, used_b = time_pings(m, pos[sl], dirs[sl], r[sl], batch=True)
    steady = [t for t, x in zip(tb, mv, strict=True) if not x]
    print(
        f"batch  update_rays_batch, {len(tb)} pings: p50 {ms(tb, 50):.3f} ms, p99 {ms(tb, 99):.3f} ms,"
        f" max {max(tb) * 1e3:.3f} ms; without the {sum(mv)} window moves p50 {ms(steady, 50):.3f},"
        f" p99 {ms(steady, 99):.3f} ms; {used_b / len(tb):.0f} rays used per ping"
    )
    print(
        f"batch  the peer's {len(tc)} pings on the copy: p50 {ms(tc, 50):.3f} ms, p99 {ms(tc, 99):.3f} ms"
        f" ({used_c / len(tc):.0f} used per ping)"
    )
    print(
        f"peer   update (sequential), {len(ts)} pings: p50 {ms(ts, 50):.3f} ms, p99 {ms(ts, 99):.3f} ms"
        f" ({used_s / len(ts):.0f} used per ping)"
    )
    print(
        f"ratio  sequential / batch, same pings: p50 x{ms(ts, 50) / ms(tc, 50):.1f},"
        f" p99 x{ms(ts, 99) / ms(tc, 99):.1f}"
        f" (targets: batch p99 <= 10 ms, >= 10x)"
    )
    # Where the batch's time goes: the same pings with every ray gated out (projection, noise
    # and gate, no update), and with every range missing (the call and the window check).
    for what, settings, rr in (
        ("gated out (projection + gate only)", dataclasses.replace(SETTINGS, gate_chi2=1e-12), r),
        ("no ranges (call + window only)", SETTINGS, np.full_like(r, np.nan)),
    ):
        g = new_map(settings)
        time_pings(g, pos[:warm], dirs[:warm], r[:warm], batch=True)
        sl = slice(warm, warm + n_batch)
        tg, _, _ = time_pings(g, pos[sl], dirs[sl], rr[sl], batch=True)
        print(f"part   {what}: p50 {ms(tg, 50):.3f} ms, p99 {ms(tg, 99):.3f} ms")
    head = ("stored cps", "p50 ms", "p99 ms", "moves", "p50/first")
    print(" ".join(f"{h:>12}" for h in head))
    p50s = []
    for target in (10**3, 10**5, 10**6):
        mm = new_map()
        fill(mm, target)
        stored = mm.n_control_points
        p, d, rr = pings(warm + n_store)
        time_pings(mm, p[:warm], d[:warm], rr[:warm], batch=True)
        t, mvs, _ = time_pings(mm, p[warm:], d[warm:], rr[warm:], batch=True)
        p50s.append(ms(t, 50))
        cells = (stored, ms(t, 50), ms(t, 99), sum(mvs), ms(t, 50) / p50s[0])
        print(" ".join(f"{c:>12.3f}" if isinstance(c, float) else f"{c:>12}" for c in cells))
    print(f"p50 spread across store sizes: {max(p50s) / min(p50s):.2f}x")


if __name__ == "__main__":
    main()
