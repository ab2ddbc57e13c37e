"""No relock when a range sensor maps beside the DVL (docs/decisions/46-no-relock-with-a-range-sensor.md):
the settings a dive with sensors resolves to, the survey's, and on canyon-wall (where the relock
fires) the multibeam's map against the DVL-only map's."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from seaspline.closedloop.loop import SurveyConfig, survey_run_config
from seaspline.io.dive import read_dive
from seaspline.replay.config import RunConfig, resolve_filter_settings
from seaspline.replay.pipeline import run_dive
from seaspline.replay.results import write_result
from seaspline.settings import FilterSettings
from seaspline.sim.dive import SimConfig, simulate_dive
from seaspline.sim.multibeam import MultibeamConfig


def test_a_dive_with_a_range_sensor_resolves_to_no_relock_unless_asked(tmp_path: Path) -> None:
    sim = SimConfig(site="soquel-4", seed=1, duration_s=10.0)
    dvl = read_dive(simulate_dive(sim, tmp_path / "dvl"))
    mb = read_dive(simulate_dive(dataclasses.replace(sim, multibeam=MultibeamConfig(16)), tmp_path / "mb"))
    cfg = RunConfig(init="dem", cp_per_km=100.0)
    assert resolve_filter_settings(cfg, dvl).relock_pings == FilterSettings().relock_pings > 0
    assert resolve_filter_settings(cfg, mb).relock_pings == 0
    asked = dataclasses.replace(cfg, filter_overrides={"relock_pings": 3})
    assert resolve_filter_settings(asked, mb).relock_pings == 3
    # The closed loop with a multibeam flies the same rule.
    assert survey_run_config(SurveyConfig()).filter_overrides == {}
    with_mb = SurveyConfig(multibeam=MultibeamConfig(16))
    assert survey_run_config(with_mb).filter_overrides == {"relock_pings": 0}
    mine = dataclasses.replace(with_mb, filter_overrides={"relock_pings": 2})
    assert survey_run_config(mine).filter_overrides == {"relock_pings": 2}


@pytest.mark.slow
def test_on_canyon_wall_the_multibeams_map_beats_the_dvl_alone(tmp_path: Path) -> None:
    """Measured 2026-12-25, seed 6, 240 s: map RMS 0.59 m with the multibeam and no relock,
    1.15 / 2.37 m for the DVL alone without / with its relock, 3.43 m with the multibeam and the
    relock."""
    sim = SimConfig(site="canyon-wall", seed=6, duration_s=240.0)
    rms = {}
    for name, cfg in (("dvl", sim), ("mb", dataclasses.replace(sim, multibeam=MultibeamConfig(128)))):
        dive = read_dive(simulate_dive(cfg, tmp_path / name))
        res = run_dive(dive, RunConfig(init="dem", cp_per_km=50.0))
        rms[name] = write_result(tmp_path / f"r-{name}", dive, res)["truth"]["map_rms_height_error_m"]
        assert (res.stats["relocks"] == 0) == (name == "mb"), (name, res.stats)
    assert rms["mb"] < 0.5 * rms["dvl"], rms
