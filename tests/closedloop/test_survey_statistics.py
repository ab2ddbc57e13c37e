"""The paper's claim in closed loop: on soquel-4, images captured while the heading
loop tracks the spline command meet the terrain more squarely than with the DVL-local
command, over independent seeds (terrain rocks, sensor noise and navigation all redrawn)."""

from __future__ import annotations

import multiprocessing
import os

import numpy as np
import pytest
from scipy.stats import ttest_rel

SEEDS = (5, 6, 7, 8, 9, 10)
CONTROLLERS = ("spline", "dvl", "dvl-world")


def captured_incidence(seed: int) -> dict[str, list[float]]:
    """Per-image incidence (deg) of a 300 s soquel-4 survey for each controller."""
    from seaspline.closedloop.camera import CameraConfig
    from seaspline.closedloop.loop import SurveyConfig, run_survey
    from seaspline.sim.prior import apriori_blur_m, apriori_surface
    from seaspline.sim.sites import get_site
    from seaspline.sim.terrain import procedural_terrain

    site = get_site("soquel-4")
    terrain = procedural_terrain(site.name, site.extent_m, 0.25, np.random.default_rng(seed))
    prior = apriori_surface(terrain, apriori_blur_m(site.name, site.dem_resolution_m), site.cp_per_km)
    out = {}
    for c in CONTROLLERS:
        cfg = SurveyConfig(controller=c, seed=seed, duration_s=300.0)  # type: ignore[arg-type]
        res = run_survey(cfg, terrain, list(site.waypoints), prior, camera=CameraConfig(width=80, height=60))
        out[c] = [k.incidence_deg for k in res["captures"] if np.isfinite(k.incidence_deg)]
    return out


@pytest.mark.slow
def test_spline_images_meet_soquel_terrain_more_squarely_than_dvl_local_ones() -> None:
    # Two processes alone; one under pytest-xdist, whose other worker has the second core (the
    # live tests there keep wall-clock deadlines).
    procs = 1 if os.environ.get("PYTEST_XDIST_WORKER") else 2
    with multiprocessing.get_context("spawn").Pool(procs) as pool:
        runs = pool.map(captured_incidence, SEEDS)
    medians = {c: np.array([np.median(r[c]) for r in runs]) for c in CONTROLLERS}
    print({c: m.round(2).tolist() for c, m in medians.items()})
    for baseline in ("dvl", "dvl-world"):
        # Paired over independent seeds (terrain, noise and navigation redrawn), one-sided: the
        # per-seed medians carry about 0.05 deg of capture-timing noise, so a sign test over a
        # handful of seeds would hinge on single close seeds.
        p = ttest_rel(medians["spline"], medians[baseline], alternative="less").pvalue
        assert p < 0.05, (baseline, p, medians)
        pooled = {c: np.median(np.concatenate([r[c] for r in runs])) for c in ("spline", baseline)}
        assert pooled["spline"] < pooled[baseline], pooled
