"""The simulated multibeam (seaspline.sim.multibeam): its rays are cast against the truth from
the true pose, stored in the recorded one, with the noise its sigma says."""

from __future__ import annotations

import csv
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from seaspline._core import HeightGrid
from seaspline.errors import SettingsError
from seaspline.frames import beam_directions_world, lever_arm_world
from seaspline.io.dive import read_dive
from seaspline.sim.dive import SimConfig, simulate_dive
from seaspline.sim.multibeam import MultibeamConfig

MB = MultibeamConfig(n_beams=64, swath_deg=120.0)


@pytest.fixture(scope="module")
def dives(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("mb")
    cfg = SimConfig(site="rocky-reef", seed=3, duration_s=15.0)
    plain = simulate_dive(cfg, root / "plain")
    with_mb = simulate_dive(dataclasses.replace(cfg, multibeam=MB), root / "mb")
    return plain, with_mb


def test_the_multibeam_changes_nothing_else_of_the_dive(dives: tuple[Path, Path]) -> None:
    plain, with_mb = dives
    for name in ("samples.csv", "dem.tif", "truth/truth_samples.csv"):
        assert (plain / name).read_bytes() == (with_mb / name).read_bytes(), name
    assert read_dive(plain).sensors == []
    (sensor,) = read_dive(with_mb).sensors
    assert sensor.meta.id == "mb0" and sensor.meta.kind == "multibeam"
    assert sensor.data.ranges_m.shape == (len(read_dive(with_mb).samples), MB.n_beams)


def test_ranges_are_the_truths_within_their_stated_sigma(dives: tuple[Path, Path]) -> None:
    _, with_mb = dives
    dive = read_dive(with_mb)
    data = dive.sensors[0].data
    truth = np.load(with_mb / "truth" / "truth_terrain.npz")
    grid = HeightGrid(truth["east_m"], truth["north_m"], truth["up_m"])
    with (with_mb / "truth" / "truth_samples.csv").open() as f:
        rows = list(csv.DictReader(f))
    col = {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}
    pos = np.column_stack([col["east_m"], col["north_m"], col["up_m"]])
    h, p, r = col["heading_deg"], col["pitch_deg"], col["roll_deg"]
    # Cast again, independently of the simulator's draw: from the true pose, along the nominal
    # (unperturbed) beams.
    origin = pos + lever_arm_world(h, p, r, MB.lever_arm_body_m)
    dirs = beam_directions_world(h, p, r, MB.beams_body())
    n, k = data.ranges_m.shape
    cast = grid.ray_cast(np.repeat(origin, k, 0), dirs.reshape(-1, 3), MB.max_range_m)
    recast = np.asarray(cast).reshape(n, k)
    ok = np.isfinite(data.ranges_m) & np.isfinite(recast)
    assert ok.mean() > 0.9
    # sigma_m is the noise model's: the z-scores' RMS is 1 (1.01 seen on 2026-12-25).
    z = (data.ranges_m[ok] - recast[ok]) / data.sigma_m[ok]
    assert 0.85 < float(np.sqrt(np.mean(z**2))) < 1.15, float(np.sqrt(np.mean(z**2)))
    assert float(np.percentile(np.abs(z), 99.9)) < 6.0
    # Stored in the recorded pose: the origin is the navigated position plus the lever arm.
    s = dive.samples
    nav = s.position_m + lever_arm_world(s.heading_deg, s.pitch_deg, s.roll_deg, MB.lever_arm_body_m)
    np.testing.assert_allclose(data.origin_m, nav, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(data.directions, axis=-1), 1.0, atol=1e-9)


def test_a_fan_spans_its_swath_across_track() -> None:
    body = MultibeamConfig(n_beams=5, swath_deg=120.0).beams_body()
    np.testing.assert_allclose(np.degrees(np.arctan2(body[:, 1], body[:, 2])), [-60, -30, 0, 30, 60])
    assert np.all(body[:, 0] == 0.0)
    with pytest.raises(SettingsError, match="n_beams"):
        MultibeamConfig(n_beams=0)
    with pytest.raises(SettingsError, match="swath_deg"):
        MultibeamConfig(swath_deg=190.0)
