"""The map must not slide: on the rough sites, with a DEM misregistered by a known offset and
a known (simulated) navigation error, the DEM registration keeps the horizontal bias B near
its truth where the joint filter lets it run away (docs/decisions.md "DEM registration")."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from seaspline.io.dive import read_dive
from seaspline.io.results import write_result
from seaspline.replay.config import RunConfig
from seaspline.replay.pipeline import run_dive
from seaspline.sim.dive import SimConfig, simulate_dive


def _bias_error(dive: Path, tmp: Path, estimator: str) -> dict[str, float]:
    d = read_dive(dive)
    cfg = RunConfig(init="dem", cp_per_km=50.0, bias_estimator=estimator)  # type: ignore[arg-type]
    metrics = write_result(tmp / estimator, d, run_dive(d, cfg))
    err: dict[str, float] = metrics["truth"]["bias_horizontal_error_m"]
    return err


@pytest.mark.slow
@pytest.mark.parametrize("site", ["rocky-reef", "canyon-wall"])
def test_registration_keeps_the_bias_where_the_joint_filter_lets_it_run(site: str, tmp_path: Path) -> None:
    dive = simulate_dive(SimConfig(site=site, seed=2, duration_s=900.0), tmp_path / "dive")
    joint = _bias_error(dive, tmp_path, "filter")
    registered = _bias_error(dive, tmp_path, "registration")
    # The first minutes are a transient (the simulated navigation starts up to 5 m off);
    # the median and the end of the dive are what a slide shows.
    assert np.isfinite(registered["p95"])
    assert registered["final"] < 0.5 * joint["final"], (registered, joint)
    assert registered["p95"] < joint["p95"], (registered, joint)
    assert registered["median"] < 2.0, registered
