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
