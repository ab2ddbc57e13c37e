"""The closed-loop survey with a multibeam beside the DVL (``survey --multibeam``): the spline
controller fuses the rays into the live step's map; the DVL's survey is otherwise the same."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from seaspline.cli import main
from seaspline.closedloop.loop import SurveyConfig, run_survey, site_survey_setup
from seaspline.sim.multibeam import MultibeamConfig

#: A three-beam DVL (120 deg apart, 25 deg from down): not the A50's four.
THREE_BEAMS = ((0.0, 25.0), (120.0, 25.0), (240.0, 25.0))


@pytest.fixture(scope="module")
def setup() -> tuple[object, ...]:
    return site_survey_setup("soquel-4", 3)


def test_a_three_beam_dvl_and_a_512_beam_multibeam_fly_one_map(setup: tuple[object, ...]) -> None:
    terrain, dem, waypoints = setup
    base = SurveyConfig(controller="spline", seed=3, duration_s=60.0, beams=THREE_BEAMS, cp_per_km=100.0)
    mb = MultibeamConfig(n_beams=512, swath_deg=120.0)
    with_mb = run_survey(dataclasses.replace(base, multibeam=mb), terrain, waypoints, dem)  # type: ignore[arg-type]
    alone = run_survey(base, terrain, waypoints, dem)  # type: ignore[arg-type]
    tally = with_mb["metrics"]["sensors"]["mb0"]
    steps = len(with_mb["series"]["t_s"])
    # Every step's ping reached the step (the first one before the map starts at most).
    assert tally["pings"] == steps and tally["pings_before_map"] <= 1, tally
    # Nearly every ray has a sounding at 3 m altitude over a 120 deg swath (1 % dropout).
    assert tally["rays"] > 0.95 * 512 * steps, tally
    assert tally["used"] > 0.9 * tally["super_rays"] > 0, tally
    # The fused map predicts each ping's rays, held back, to a few centimetres (2 cm + 0.1 % of
    # the range is the sonar's noise; the map's 10 m knots hold no finer relief). The previous
    # swath, 4 cm behind at 0.2 m/s and 5 Hz, does better still (0.021 vs 0.034 m measured
    # 2026-12-25): a survey multibeam overlaps itself ping to ping.
    assert tally["map_prediction_error_m_median"] < 0.05, tally
    assert "sensors" not in alone["metrics"]
    # The rays reach the map the command comes from.
    assert np.isfinite(with_mb["series"]["command_deg"]).all()
    assert not np.array_equal(with_mb["series"]["command_deg"], alone["series"]["command_deg"])


def test_controllers_that_steer_by_the_dvl_are_unchanged_by_a_multibeam(setup: tuple[object, ...]) -> None:
    terrain, dem, waypoints = setup
    base = SurveyConfig(controller="dvl", seed=3, duration_s=30.0)
    mb = dataclasses.replace(base, multibeam=MultibeamConfig(n_beams=64))
    a = run_survey(base, terrain, waypoints, dem)  # type: ignore[arg-type]
    b = run_survey(mb, terrain, waypoints, dem)  # type: ignore[arg-type]
    for key in ("command_deg", "heading_deg", "tilt_deg"):
        assert np.array_equal(a["series"][key], b["series"][key]), key


def test_survey_multibeam_from_the_command_line(tmp_path: Path) -> None:
    out = tmp_path / "s"
    args = ["survey", "--site", "soquel-4", "--controller", "spline", "--duration-s", "20"]
    assert main([*args, "--camera", "32x24", "--multibeam", "128,120", "--out", str(out)]) == 0
    metrics = json.loads((out / "spline" / "metrics.json").read_text())
    assert metrics["sensors"]["mb0"]["rays"] > 0
    # A bad fan is refused before anything is written.
    assert main([*args, "--multibeam", "0", "--out", str(tmp_path / "bad")]) == 2
    assert not (tmp_path / "bad").exists()
