"""Timing helpers shared by the benchmarks: medians of repeated runs, machine facts."""

from __future__ import annotations

import os
import platform
import statistics
import time
from collections.abc import Callable
from datetime import date


def median_s(fn: Callable[[], object], repeat: int = 7, min_time_s: float = 0.05) -> float:
    """Median wall time of one call of ``fn``, seconds (each sample loops to ``min_time_s``)."""
    fn()  # warm up
    samples = []
    for _ in range(repeat):
        n = 0
        t0 = time.perf_counter()
        while True:
            fn()
            n += 1
            dt = time.perf_counter() - t0
            if dt >= min_time_s:
                break
        samples.append(dt / n)
    return statistics.median(samples)


def machine() -> str:
    """One line describing the machine and date."""
    cpu = platform.processor() or "unknown cpu"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return f"{date.today().isoformat()}, {cpu}, {os.cpu_count()} cores, Python {platform.python_version()}"


def row(name: str, ours_s: float, peer: str, peer_s: float, n: int | None = None) -> str:
    """A result line: times, throughput when ``n`` is given, and the speed ratio."""
    rate = f"  {n / ours_s / 1e6:8.2f} M/s vs {n / peer_s / 1e6:8.3f} M/s" if n else ""
    times = f"{ours_s * 1e3:10.3f} ms  {peer:<22} {peer_s * 1e3:10.3f} ms"
    return f"{name:<44} {times}{rate}  x{peer_s / ours_s:7.1f}"
