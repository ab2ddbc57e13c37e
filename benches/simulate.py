"""Simulator benchmark: wall time to simulate a 30-minute dive, and the ray-casting rate of
the core's height grid against a vectorised numpy bilinear ray march in the same run."""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from benches._timing import machine, median_s
from seaspline import HeightGrid
from seaspline.sim import SimConfig, simulate_dive


def numpy_march(
    z: np.ndarray, h: float, o: np.ndarray, d: np.ndarray, step: float = 0.01, tmax: float = 20.0
) -> np.ndarray:
    """First crossing of rays through a bilinear grid by fixed 1 cm steps (vectorised)."""
    from scipy.ndimage import map_coordinates

    ts = np.arange(0.0, tmax, step)
    out = np.full(len(o), np.nan)
    for k in range(len(o)):
        p = o[k] + ts[:, None] * d[k]
        hz = map_coordinates(z, [p[:, 1] / h, p[:, 0] / h], order=1, mode="nearest")
        below = np.flatnonzero(p[:, 2] <= hz)
        if len(below):
            out[k] = ts[below[0]]
    return out


def main() -> None:
    print(f"seaspline simulator benchmarks, {machine()}")
    times = []
    for seed in (1, 2, 3):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            simulate_dive(SimConfig(site="soquel-4", seed=seed, duration_s=1800.0), Path(tmp) / "dive")
            times.append(time.perf_counter() - t0)
    med = statistics.median(times)
    print(f"simulate a 30-minute soquel-4 dive (9000 pings, 1001 x 1001 truth grid): median {med:.2f} s")
    rng = np.random.default_rng(0)
    h = 0.25
    e = np.arange(0, 250.0 + h / 2, h)
    z = rng.normal(0, 0.3, (len(e), len(e)))
    grid = HeightGrid(e, e, z)
    n = 20_000
    o = np.column_stack([rng.uniform(50, 200, n), rng.uniform(50, 200, n), np.full(n, 3.0)])
    tilt = np.radians(30.0)
    az = rng.uniform(0, 2 * np.pi, n)
    d = np.column_stack([np.sin(tilt) * np.sin(az), np.sin(tilt) * np.cos(az), -np.full(n, np.cos(tilt))])
    t_core = median_s(lambda: grid.ray_cast(o, d, 50.0))
    m = 200
    t_np = median_s(lambda: numpy_march(z, h, o[:m], d[:m]), repeat=3, min_time_s=0.0)
    rate_core, rate_np = n / t_core, m / t_np
    print(f"ray casting: core {rate_core / 1e6:.2f} M rays/s, numpy 1 cm march {rate_np / 1e3:.2f} k rays/s")
    print(f"  ratio x{rate_core / rate_np:.0f}")
