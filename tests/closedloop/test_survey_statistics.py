"""The paper's claim in closed loop: on soquel-4, images captured while the heading
loop tracks the paper's spline command meet the terrain more squarely than with the DVL-local
command, over independent seeds (terrain rocks, sensor noise and navigation all redrawn). The
live step (the ``spline`` controller) does not yet: its numbers are in
docs/decisions/43-survey-flies-the-live-step.md (measured, not run here: with it the test took
230 s of the slow tier's wall time on 2026-12-25, against 112 s without).

The surveys are 200 s long (2026-12-25): paired one-sided p against dvl / dvl-world 0.014 /
0.0056 at 200 s and 0.029 / 0.0029 at 300 s (pooled medians 1.13 vs 1.36 / 1.42 deg at 200 s,
1.24 vs 1.43 / 1.59 at 300 s), so the shorter survey tests the claim as hard for 2/3 the time."""

from __future__ import annotations

import multiprocessing
import os

import numpy as np
import pytest
from scipy.stats import ttest_rel

SEEDS = (5, 6, 7, 8, 9, 10)
CONTROLLERS = ("paper", "dvl", "dvl-world")


def captured_incidence(seed: int) -> dict[str, list[float]]:
    """Per-image incidence (deg) of a 200 s soquel-4 survey for each controller."""
    from seaspline.closedloop.camera import CameraConfig
    from seaspline.closedloop.loop import SurveyConfig, run_survey
    from seaspline.sim.prior import apriori_blur_m, survey_dem
    from seaspline.sim.sites import get_site
    from seaspline.sim.terrain import procedural_terrain

    site = get_site("soquel-4")
    terrain = procedural_terrain(site.name, site.extent_m, 0.25, np.random.default_rng(seed))
    dem = survey_dem(terrain, apriori_blur_m(site.name, site.dem_resolution_m), site.dem_resolution_m)
    out = {}
    for c in CONTROLLERS:
        cfg = SurveyConfig(controller=c, seed=seed, duration_s=200.0, cp_per_km=site.cp_per_km)  # type: ignore[arg-type]
        res = run_survey(cfg, terrain, list(site.waypoints), dem, camera=CameraConfig(width=80, height=60))
        out[c] = [k.incidence_deg for k in res["captures"] if np.isfinite(k.incidence_deg)]
    return out


@pytest.fixture(scope="module")
def medians_and_runs() -> tuple[dict[str, np.ndarray], list[dict[str, list[float]]]]:
    # Two processes alone; one under pytest-xdist, whose other worker has the second core (the
    # live tests there keep wall-clock deadlines).
    procs = 1 if os.environ.get("PYTEST_XDIST_WORKER") else 2
    with multiprocessing.get_context("spawn").Pool(procs) as pool:
        runs = pool.map(captured_incidence, SEEDS)
    medians = {c: np.array([np.median(r[c]) for r in runs]) for c in CONTROLLERS}
    print({c: m.round(2).tolist() for c, m in medians.items()})
    return medians, runs


def _assert_better_than_the_dvl_loops(
    controller: str, medians: dict[str, np.ndarray], runs: list[dict[str, list[float]]]
) -> None:
    for baseline in ("dvl", "dvl-world"):
        # Paired over independent seeds (terrain, noise and navigation redrawn), one-sided: the
        # per-seed medians carry about 0.05 deg of capture-timing noise, so a sign test over a
        # handful of seeds would hinge on single close seeds.
        p = ttest_rel(medians[controller], medians[baseline], alternative="less").pvalue
        assert p < 0.05, (baseline, p, medians)
        pooled = {c: np.median(np.concatenate([r[c] for r in runs])) for c in (controller, baseline)}
        assert pooled[controller] < pooled[baseline], pooled


@pytest.mark.slow
def test_the_papers_method_meets_soquel_terrain_more_squarely_than_dvl_local_ones(
    medians_and_runs: tuple[dict[str, np.ndarray], list[dict[str, list[float]]]],
) -> None:
    _assert_better_than_the_dvl_loops("paper", *medians_and_runs)
