"""One step factory (seaspline.replay.step_factory.build_step) for run, live and the soak: no
other module builds a ReplayStep, and the step it builds holds B on the navigation with a DEM
by default (the soak once estimated B while live held it) and estimates it with --bias filter."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

import seaspline
from seaspline.frames import beam_directions_world, beam_vectors_body
from seaspline.io.dem import Dem, write_dem
from seaspline.io.dive import Noise
from seaspline.replay.config import RunConfig, filter_settings_for
from seaspline.replay.maps import square_box
from seaspline.replay.step import PingInput
from seaspline.replay.step_factory import build_step

PACKAGE = Path(seaspline.__file__).parent


def test_only_the_factory_builds_a_replay_step() -> None:
    builders = sorted(
        p.relative_to(PACKAGE).as_posix() for p in PACKAGE.rglob("*.py") if "ReplayStep(" in p.read_text()
    )
    assert builders == ["replay/step_factory.py"], builders


def _bias_after_pings(tmp_path: Path, bias: str, rng: np.random.Generator) -> np.ndarray:
    """B after 150 pings over flat ground 4 m below a vehicle going east, the DEM 0.5 m deep."""
    east, north = np.arange(-100.0, 201.0, 2.0), np.arange(100.0, -101.0, -2.0)
    dem = Dem(east, north, np.full((len(north), len(east)), -54.5), None)
    dem_file = tmp_path / f"dem-{bias}.tif"
    write_dem(dem, dem_file)
    cfg = dataclasses.replace(RunConfig(init="dem", cp_per_km=50.0), bias_estimator=bias)  # type: ignore[arg-type]
    body = beam_vectors_body([45.0, 135.0, 225.0, 315.0], [30.0] * 4)
    slant_m = 4.0 / np.cos(np.radians(30.0))
    settings = filter_settings_for("dem", Noise(), np.full(4, slant_m), cfg.cp_per_km)
    step = build_step(
        cfg,
        settings,
        4,
        dem=dem,
        dem_file=dem_file,
        box=dem.extent_m,
        online_box=lambda en: square_box(en[0], en[1], 250.0),
        first_heading_deg=90.0,
        t0_s=0.0,
    )
    dirs = beam_directions_world(np.array([90.0]), np.array([0.0]), np.array([0.0]), body)[0]
    for i in range(150):
        pos = np.array([0.5 * 0.2 * i, 0.0, -50.0])
        ranges = slant_m + rng.normal(0.0, 0.02, 4)
        step.step(
            PingInput(
                t_s=0.2 * i,
                position_m=pos,
                dvl_position_m=pos,
                directions=dirs,
                ranges_m=ranges,
                heading_deg=90.0,
                previous_altitude_m=4.0,
            )
        )
    return np.asarray(step.rec.bias_m[-1], dtype=float)


def test_the_built_step_holds_b_by_default_and_estimates_it_with_the_filter(
    tmp_path: Path, rng: np.random.Generator
) -> None:
    held = _bias_after_pings(tmp_path, "navigation", rng)
    estimated = _bias_after_pings(tmp_path, "filter", rng)
    # Held: a zero prior and no walk leave only round-off (1e-26 m here).
    assert np.linalg.norm(held) < 1e-9, held
    assert np.linalg.norm(estimated) > 1e-3, estimated


def test_live_and_the_surveys_spline_controller_fly_the_same_step(
    tmp_path: Path, rng: np.random.Generator
) -> None:
    """`seaspline live --dem` and `seaspline survey --controller spline` build their step in one
    place (build_live_step): from equal settings, DEM and pings their commands are equal bit
    for bit (the survey once flew a map of its own with other settings)."""
    from seaspline.closedloop.controllers import Observation, StepSource
    from seaspline.live.loop import LiveConfig, LiveLoop
    from seaspline.live.sim_sockets import free_udp_port
    from seaspline.live.sources import DvlSource

    east = north = np.arange(0.0, 101.0, 2.0)
    ee, nn = np.meshgrid(east, north)
    dem = Dem(east, north, -50.0 + 0.2 * ee + 2.0 * np.sin(nn / 15.0), None)
    dem_file = tmp_path / "dem.tif"
    write_dem(dem, dem_file)
    run = RunConfig(init="dem", cp_per_km=50.0, relief_memory=False, footprint_blend=True)
    live = LiveLoop(
        LiveConfig(
            dvl=DvlSource("waterlinked", host="127.0.0.1", port=1),
            mavlink=f"udpin:127.0.0.1:{free_udp_port()}",
            run=run,
            dem=dem_file,
        )
    )
    survey = StepSource(run, Noise(), dem)
    body = beam_vectors_body([45.0, 135.0, 225.0, 315.0], [30.0] * 4)
    dirs = beam_directions_world(np.array([30.0]), np.array([0.0]), np.array([0.0]), body)[0]
    live_step = None
    got_live, got_survey = [], []
    for i in range(200):
        east_m, north_m = 30.0 + 0.1 * i, 40.0 + 0.17 * i
        ground_m = -50.0 + 0.2 * east_m + 2.0 * np.sin(north_m / 15.0)
        pos = np.array([east_m, north_m, ground_m + 4.0])
        # About 4 m over the ground (the slant ranges of a locally flat floor, with noise).
        ranges = 4.0 / -dirs[:, 2] + rng.normal(0.0, 0.03, 4)
        ping = PingInput(0.2 * i, pos, pos, dirs, ranges, 30.0, float("nan"))
        if live_step is None:
            live_step = live._new_step(ranges, (pos[0], pos[1]), 30.0, ping.t_s, 4)
        cmd = live_step.step(ping)
        got_live.append(cmd.heading_deg if cmd is not None and cmd.valid else None)
        heading, _ = survey.step(Observation(ping, 30.0, (0.0, 0.0)), 0.2)
        got_survey.append(heading if survey.step_ is not None and survey.step_.rec.spline[-1].valid else None)
    assert live_step is not None and survey.step_ is not None
    assert survey.step_.settings == live_step.settings and survey.step_.cfg == live_step.cfg
    assert sum(h is not None for h in got_live) > 150
    assert got_survey == got_live
