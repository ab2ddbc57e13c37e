"""The map must not slide: on the rough sites, with a DEM misregistered by a known offset and
a known (simulated) navigation error, the default (B held on the navigation) and the DEM
registration keep the horizontal bias B near its truth where the joint filter lets it run
away (docs/decisions/09-navigation-held-bias.md, docs/decisions/10-dem-registration.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from seaspline.io.dive import read_dive
from seaspline.replay.config import RunConfig
from seaspline.replay.pipeline import run_dive
from seaspline.replay.results import write_result
from seaspline.sim.dive import SimConfig, simulate_dive


def _metrics(dive: Path, tmp: Path, estimator: str) -> dict[str, Any]:
    d = read_dive(dive)
    cfg = RunConfig(init="dem", cp_per_km=50.0, bias_estimator=estimator)  # type: ignore[arg-type]
    return write_result(tmp / estimator, d, run_dive(d, cfg))


def _truth_offset_m(dive: Path) -> float:
    """The largest |navigation error - DEM misregistration| of the dive (B's own truth): what
    B = 0 is off by at worst."""
    from seaspline.replay.metrics import dem_bias_truth_m, read_truth_samples

    d = read_dive(dive)
    ts = read_truth_samples(dive / "truth")
    nav = np.column_stack([d.samples.east_m - ts["east_m"], d.samples.north_m - ts["north_m"]])
    return float(np.linalg.norm(dem_bias_truth_m(nav, dive / "truth"), axis=1).max())


@pytest.mark.slow
@pytest.mark.parametrize("site", ["rocky-reef", "canyon-wall"])
def test_the_default_and_the_registration_keep_the_bias_where_the_joint_filter_lets_it_run(
    site: str, tmp_path: Path
) -> None:
    dive = simulate_dive(SimConfig(site=site, seed=2, duration_s=900.0), tmp_path / "dive")
    joint = _metrics(dive, tmp_path, "filter")
    held = _metrics(dive, tmp_path, "navigation")
    registered = _metrics(dive, tmp_path, "registration")
    je, he, re = (m["truth"]["bias_horizontal_error_m"] for m in (joint, held, registered))
    # The joint filter slides: B ends metres beyond anything the truth reaches.
    bound = _truth_offset_m(dive)
    assert je["max"] > bound + 2.0, (je, bound)
    # Held on the navigation, B is off by B's own truth and never more.
    assert he["max"] <= bound + 1e-6, (he, bound)
    assert he["p95"] < je["p95"], (he, je)
    # The registration estimates B: the first minutes are a transient (the simulated
    # navigation starts up to 5 m off); the median and the p95 show whether it slides (the
    # joint filter's last sample alone moves by metres with any change to the map's
    # updates).
    assert np.isfinite(re["p95"])
    assert re["median"] < 0.5 * je["median"], (re, je)
    assert re["p95"] < je["p95"], (re, je)
    assert re["median"] < 2.0, re
