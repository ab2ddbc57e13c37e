"""Unbounded-map benchmarks: per-ping latency (4 beams + command) of ``SplineTerrainMap`` at
10^3, 10^5 and 10^6 stored control points, with the window moves amortised in (and their own
p99), against the dense ``SplineTerrainFilter`` of the same window size in the same run;
memory per stored control point; a 20 km track on a 10^6-point map within its RSS."""

from __future__ import annotations

import resource
import statistics
import time

import numpy as np
from numpy.typing import NDArray

import seaspline
from benches._timing import machine
from seaspline.frames import beam_directions_world, beam_vectors_body
from seaspline.settings import FilterSettings

F64 = NDArray[np.float64]
SPACING_M = 10.0
WINDOW_CP = 12
SETTINGS = FilterSettings(sigma_xy_m=0.3, sigma_z_m=2.0, sigma_bias_m=0.5, position_sigma_m=0.2)
BODY = beam_vectors_body([45.0, 135.0, 225.0, 315.0], [30.0] * 4)


def truth(e: F64, n: F64) -> F64:
    return np.asarray(-40.0 + 0.03 * e + 1.5 * np.sin(e / 37.0) * np.cos(n / 29.0))


def track(n_pings: int, step_m: float = 0.5) -> tuple[F64, F64, F64]:
    """A straight line east at 5 m altitude: positions (n, 3), beams (n, 4, 3), ranges (n, 4).
    Ranges come from a flat-facet approximation of ``truth`` at each hit's footprint (the
    latency does not depend on the terrain)."""
    e = np.arange(n_pings, dtype=np.float64) * step_m
    n = 3.0 * np.sin(e / 200.0)
    pos = np.column_stack([e, n, truth(e, n) + 5.0])
    dirs = beam_directions_world(np.full(n_pings, 90.0), np.zeros(n_pings), np.zeros(n_pings), BODY)
    # Two fixed-point passes of r = (z - truth(hit)) / -d_z.
    r = np.full((n_pings, 4), 5.0 / np.cos(np.radians(30.0)))
    for _ in range(3):
        hit = pos[:, None, :] + r[..., None] * dirs
        r = (pos[:, None, 2] - truth(hit[..., 0], hit[..., 1])) / -dirs[..., 2]
    return pos, dirs, r


def rss_mb() -> float:
    """Peak resident set size of this process, MB (Linux reports kB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def ping_times(
    f: seaspline.SplineTerrainMap | seaspline.SplineTerrainFilter, pos: F64, dirs: F64, r: F64
) -> tuple[list[float], list[bool]]:
    """Per-ping wall times (s) of predict + update + command, and whether the window moved."""
    times, moved = [], []
    last = f.map_stats["window_moves"] if isinstance(f, seaspline.SplineTerrainMap) else 0
    for k in range(len(pos)):
        t0 = time.perf_counter()
        f.predict(0.2)
        f.update(pos[k], dirs[k], r[k])
        f.command(pos[k])
        times.append(time.perf_counter() - t0)
        if isinstance(f, seaspline.SplineTerrainMap):
            now = f.map_stats["window_moves"]
            moved.append(now != last)
            last = now
        else:
            moved.append(False)
    return times, moved


def new_map() -> seaspline.SplineTerrainMap:
    plane = [0.0, 0.0, -40.0]
    return seaspline.SplineTerrainMap(SPACING_M, (0.0, 0.0), WINDOW_CP, SETTINGS, plane_point=plane)


def pct(xs: list[float], q: float) -> float:
    return float(np.percentile(xs, q)) * 1e3


def main() -> None:
    print(f"seaspline map benchmarks, {machine()}")
    print(f"window {WINDOW_CP} x {WINDOW_CP} control points at {SPACING_M:g} m (N = {3 * WINDOW_CP**2 + 3})")
    pos, dirs, r = track(4000)
    # Peer: the dense filter on the window's own surface, same pings, no window moves (its
    # surface covers the first 90 m; it only sees the pings over it).
    dense = seaspline.SplineTerrainFilter(new_map().window_surface, SETTINGS)
    inside = np.abs(pos[:, 0]) < 25.0
    pd, _ = ping_times(dense, pos[inside], dirs[inside], r[inside])
    print(
        f"dense SplineTerrainFilter (same N), {inside.sum()} pings:"
        f" p50 {pct(pd, 50):.3f} ms, p99 {pct(pd, 99):.3f} ms"
    )
    head = ("stored cps", "p50 ms", "p99 ms", "p99 moves ms", "moves", "p50/dense", "B/cp")
    print(" ".join(f"{h:>12}" for h in head))
    p50s = []
    for target in (10**3, 10**5, 10**6):
        m = new_map()
        before = rss_mb()
        side = int(np.ceil(np.sqrt(target))) * SPACING_M
        if target > 2000:
            # Fill the store: the surface over a square of `target` control points creates its tiles.
            m.surface((-side / 2, -side / 2, side / 2, side / 2))
        stored = m.n_control_points
        after = rss_mb()
        bytes_per_cp = (after - before) * 1e6 / max(stored, 1) if target > 2000 else float("nan")
        times, moved = ping_times(m, pos, dirs, r)
        steady = [t for t, mv in zip(times, moved, strict=True) if not mv]
        moves = [t for t, mv in zip(times, moved, strict=True) if mv]
        p50s.append(pct(times, 50))
        cells = (stored, pct(times, 50), pct(times, 99), pct(moves, 99) if moves else float("nan"))
        more = (len(moves), pct(times, 50) / pct(pd, 50), bytes_per_cp)
        print(" ".join(f"{c:>12.3f}" if isinstance(c, float) else f"{c:>12}" for c in (*cells, *more)))
        del steady
    print(f"p50 spread across store sizes: {max(p50s) / min(p50s):.2f}x (target <= 1.3x)")
    # A 20 km track on the 10^6-point map: RSS stays bounded.
    m = new_map()
    m.surface((-5000.0, -5000.0, 5000.0, 5000.0))
    pos, dirs, r = track(40_000)
    pos[:, 0] -= 5000.0 - 1.0  # cross the whole map west to east
    t0 = time.perf_counter()
    times, _ = ping_times(m, pos, dirs, r)
    print(
        f"20 km track over {m.n_control_points} stored control points: {len(times)} pings in"
        f" {time.perf_counter() - t0:.1f} s, median {statistics.median(times) * 1e3:.3f} ms,"
        f" peak RSS {rss_mb():.0f} MB, {m.stats['used']} of {4 * len(times)} beams used"
    )


if __name__ == "__main__":
    main()
