"""A dive with a three-beam DVL and two multibeams (512 rays over 130 deg, and a narrower
64-ray one on another lever arm) through ``run`` and both exports: every sensor's pings reach
the map, the MCAP carries each sensor's soundings on its own channel, and the GeoTIFF counts
both sensors' soundings as ground seen."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import rasterio
from mcap.reader import make_reader

from seaspline.cli import main
from seaspline.io.dive import Beam, read_dive
from seaspline.sim.dive import SimConfig, simulate_dive
from seaspline.sim.multibeam import MultibeamConfig

THREE = (Beam(0.0, 30.0), Beam(120.0, 30.0), Beam(240.0, 30.0))
SIM = SimConfig(site="rocky-reef", seed=6, duration_s=30.0, beams=THREE)
WIDE = MultibeamConfig(n_beams=512, swath_deg=130.0)
NARROW = MultibeamConfig(n_beams=64, swath_deg=60.0, lever_arm_body_m=(-0.3, 0.1, 0.3), sensor_id="mb1")


@pytest.fixture(scope="module")
def two_sensor_dive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The simulator flies one multibeam per dive on its own random stream, so the same dive
    with the other multibeam has the same samples: its sensor is moved in beside the first."""
    root = tmp_path_factory.mktemp("two")
    wide = simulate_dive(dataclasses.replace(SIM, multibeam=WIDE), root / "dive")
    narrow = simulate_dive(dataclasses.replace(SIM, multibeam=NARROW), root / "narrow")
    assert (wide / "samples.csv").read_bytes() == (narrow / "samples.csv").read_bytes()
    shutil.copy(narrow / "sensors" / "mb1.npz", wide / "sensors" / "mb1.npz")
    meta = json.loads((wide / "dive.json").read_text())
    meta["sensors"] += json.loads((narrow / "dive.json").read_text())["sensors"]
    (wide / "dive.json").write_text(json.dumps(meta, indent=2))
    return wide


def test_two_multibeams_and_a_three_beam_dvl_run_and_export(two_sensor_dive: Path, tmp_path: Path) -> None:
    dive = read_dive(two_sensor_dive)
    assert [s.meta.id for s in dive.sensors] == ["mb0", "mb1"]
    assert [s.data.ranges_m.shape[1] for s in dive.sensors] == [512, 64]
    result = tmp_path / "r"
    assert main(["run", str(two_sensor_dive), "--out", str(result), "--init", "dem"]) == 0
    metrics = json.loads((result / "metrics.json").read_text())
    n = len(dive.samples)
    for sensor in dive.sensors:
        tally = metrics["sensors"][sensor.meta.id]
        # Every ping reached the step; the map took most of the super-rays after it started.
        assert tally["pings"] == n and tally["used"] > 0.8 * (tally["super_rays"]), tally
        assert tally["rays"] == int(np.isfinite(sensor.data.ranges_m).sum()), tally
    assert metrics["filter"]["beams_used"] > 0

    mcap = tmp_path / "r.mcap"
    assert main(["export", "mcap", str(result), "--out", str(mcap)]) == 0
    counts: dict[str, int] = {}
    with open(mcap, "rb") as f:
        for _, channel, _ in make_reader(f).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    assert counts.get("/sensors/mb0/soundings") == counts.get("/sensors/mb1/soundings") == n, counts

    tif = tmp_path / "map.tif"
    assert main(["export-map", str(result), "--out", str(tif), "--resolution-m", "1"]) == 0
    with rasterio.open(tif) as r:
        height, seen = r.read(1), r.read(2)
    assert np.isfinite(height).any() and np.nanmax(seen) > 0
