"""B under a DVL-only navigation (docs/decisions/42-bias-under-dead-reckoning.md): on a
simulated lawnmower over the rocky reef with a 3 % drift and no USBL, the registration's B
halves the disagreement between passes at the crossings (against B held at zero) and keeps B
within the DEM's cell, over seeds."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from seaspline.errors import SettingsError
from seaspline.io.dem import read_dem
from seaspline.io.dive import read_dive
from seaspline.replay.crossings import crossing_disagreement
from seaspline.replay.metrics import dem_bias_truth_m, read_truth_samples
from seaspline.replay.registration import DemRegistration, RegistrationSettings, register_pings
from seaspline.sim.dive import SimConfig, simulate_dive


@pytest.mark.slow
def test_the_registration_halves_the_crossing_disagreement_of_a_dvl_only_lawnmower(tmp_path: Path) -> None:
    ratios, errors = [], []
    for seed in (1, 2, 3):
        cfg = SimConfig(
            site="rocky-reef",
            seed=seed,
            duration_s=1200.0,
            navigation="dvl",
            nav_drift_percent=3.0,
            route="lawnmower",
        )
        dive = read_dive(simulate_dive(cfg, tmp_path / f"dive{seed}"))
        s = dive.samples
        assert dive.dem_path is not None and dive.meta.navigation_drift_percent == 3.0
        hits = dive.beam_hits_m()
        reg = DemRegistration(
            read_dem(dive.dem_path),
            RegistrationSettings(walk_m_per_sqrt_s=0.002, drift_percent=dive.meta.navigation_drift_percent),
        )
        track = register_pings(reg, s.t_s, hits, s.position_m[:, :2])
        held = crossing_disagreement(s.t_s, hits)
        estimated = crossing_disagreement(s.t_s, hits, track.bias_m)
        assert held.pairs > 1000 and estimated.pairs > 1000, (held, estimated)
        ratios.append(estimated.median_m / held.median_m)
        truth = read_truth_samples(dive.path / "truth")
        nav_error = np.column_stack([s.east_m - truth["east_m"], s.north_m - truth["north_m"]])
        target = dem_bias_truth_m(nav_error, dive.path / "truth")
        errors.append(float(np.median(np.linalg.norm(track.bias_m[:, :2] - target, axis=1))))
    assert float(np.median(ratios)) <= 0.5, ratios
    # The reef's DEM cell is 2 m.
    assert max(errors) <= 2.0, errors


def test_auto_registers_b_where_the_navigation_drifts_and_holds_it_where_it_does_not(tmp_path: Path) -> None:
    import dataclasses

    from seaspline.replay.runner import RunOptions, run_config

    usbl = read_dive(simulate_dive(SimConfig(site="sediment-plain", duration_s=30.0), tmp_path / "usbl"))
    dr_cfg = SimConfig(site="sediment-plain", duration_s=30.0, navigation="dvl", nav_drift_percent=0.5)
    dr = read_dive(simulate_dive(dr_cfg, tmp_path / "dr"))
    assert run_config(usbl, RunOptions()).bias_estimator == "navigation"
    assert run_config(dr, RunOptions()).bias_estimator == "registration"
    assert run_config(usbl, RunOptions(nav_drift_percent=1.0)).bias_estimator == "registration"
    assert run_config(usbl, RunOptions(settings=("nav_drift_percent=1",))).bias_estimator == "registration"
    assert run_config(dr, RunOptions(nav_drift_percent=0.0)).bias_estimator == "navigation"
    assert run_config(dr, RunOptions(bias="navigation")).bias_estimator == "navigation"
    with pytest.raises(SettingsError, match="--bias"):
        run_config(dr, RunOptions(bias="sideways"))
    with pytest.raises(SettingsError, match="--nav-drift"):
        run_config(dr, dataclasses.replace(RunOptions(), nav_drift_percent=-1.0))
