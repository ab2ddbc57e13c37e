"""``seaspline demo``: simulate a built-in site, replay it with both initialisations (a-priori
DEM and online) and write the report. The online replay runs in a second process beside the
DEM one (both are single-threaded), in turn on a one-core machine."""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from contextlib import AbstractContextManager, nullcontext
from pathlib import Path
from typing import Any, NamedTuple

from seaspline.choices import Init
from seaspline.io.dive import read_dive
from seaspline.replay.config import RunConfig
from seaspline.replay.pipeline import run_dive
from seaspline.replay.results import write_result
from seaspline.report.html import write_report
from seaspline.sim.dive import SimConfig, simulate_dive
from seaspline.sim.sites import get_site

Progress = Callable[[str], AbstractContextManager[Callable[[str, float], None] | None]]


class DemoResult(NamedTuple):
    """What the demo wrote: metrics per initialisation ("dem", "online"), the report page,
    and the number of samples in the simulated dive."""

    metrics: dict[str, dict[str, Any]]
    page: Path
    samples: int


def replay_to_folder(
    dive_dir: str | os.PathLike[str], init: Init, cp_per_km: float, out: str | os.PathLike[str]
) -> dict[str, Any]:
    """Read a dive, replay it with ``init`` at ``cp_per_km`` and write the result folder
    ``out``; returns its metrics. Top-level so a worker process can run it."""
    dive = read_dive(dive_dir)
    # The default of ``seaspline run``: the map's levels chosen from the dive (cp_per_km is the
    # fallback of an empty bank).
    cfg = RunConfig(init=init, cp_per_km=cp_per_km, cp_per_km_auto=True)
    return write_result(Path(out), dive, run_dive(dive, cfg))


def run_demo(
    site_name: str,
    out: Path,
    progress: Progress | None = None,
    *,
    duration_s: float = SimConfig.duration_s,
) -> DemoResult:
    """Simulate ``site_name`` (its built-in seed) for ``duration_s`` seconds (default 30
    minutes) into ``out/dive``, replay it into ``out/run_dem`` and ``out/run_online``, and write
    ``out/report.html``."""
    stage = progress or (lambda title: nullcontext(None))
    site = get_site(site_name)
    with stage(f"simulating {site.name}") as report:
        dive_dir = simulate_dive(
            SimConfig(site=site.name, seed=site.seed, duration_s=duration_s),
            out / "dive",
            progress=report,
            overwrite=True,
        )
    dive = read_dive(dive_dir)
    metrics: dict[str, dict[str, Any]] = {}
    online_init: Init = "online"
    online_args = (dive_dir, online_init, site.cp_per_km, out / "run_online")
    spawn = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=1, mp_context=spawn) as pool:
        online = pool.submit(replay_to_folder, *online_args) if (os.cpu_count() or 1) > 1 else None
        with stage("replaying (dem init)") as report:
            res = run_dive(
                dive, RunConfig(init="dem", cp_per_km=site.cp_per_km, cp_per_km_auto=True), progress=report
            )
        metrics["dem"] = write_result(out / "run_dem", dive, res)
        with stage("replaying (online init)"):
            metrics["online"] = online.result() if online is not None else replay_to_folder(*online_args)
    page = write_report([out / "run_dem", out / "run_online"], out)
    return DemoResult(metrics, page, len(dive.samples))
