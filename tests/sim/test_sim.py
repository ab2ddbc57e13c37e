"""Simulator: navigation fusion, and DVL hits of a simulated dive lying on the truth."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from seaspline import HeightGrid
from seaspline.frames import beam_directions_world, beam_vectors_body, lever_arm_world
from seaspline.io.dive import read_dive
from seaspline.sim import SimConfig, simulate_dive
from seaspline.sim.navigation import NavConfig, complementary_filter, usbl_fixes


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_complementary_filter_beats_dead_reckoning_and_usbl(seed: int) -> None:
    # Measured 2026-12-24 over seeds 1-5: the fused RMS is 0.10-0.16x dead reckoning's and
    # 0.074-0.078x the USBL fixes'; the margins below leave 2-3x of that.
    rng = np.random.default_rng(seed)
    dt, n = 0.2, 5 * 3600 * 2  # two hours at 5 Hz
    t = np.arange(n, dtype=np.float64) * dt
    heading = np.cumsum(rng.normal(0, 0.01, n))
    vel = 0.2 * np.column_stack([np.sin(heading), np.cos(heading)])
    en = np.cumsum(vel, axis=0) * dt
    cfg = NavConfig()
    # DVL velocity with white noise and a small scale-factor bias (0.5%).
    vel_meas = 1.005 * vel + cfg.velocity_sigma_m_s * rng.standard_normal(vel.shape)
    t_fix, fixes = usbl_fixes(t, en, cfg, rng)
    fused = complementary_filter(t, vel_meas, t_fix, fixes, cfg, en[0])
    dead = en[0] + np.cumsum(vel_meas, axis=0) * dt
    err = fused - en
    rms_fused = float(np.sqrt(np.mean(np.sum(err**2, 1))))
    rms_dr = float(np.sqrt(np.mean(np.sum((dead - en) ** 2, 1))))
    usbl_err = fixes - np.column_stack([np.interp(t_fix, t, en[:, 0]), np.interp(t_fix, t, en[:, 1])])
    rms_usbl = float(np.sqrt(np.mean(np.sum(usbl_err**2, 1))))
    print(f"RMS error: fused {rms_fused:.2f} m, dead reckoning {rms_dr:.2f} m, USBL {rms_usbl:.2f} m")
    assert rms_fused < 0.3 * rms_dr and rms_fused < 0.2 * rms_usbl
    assert np.abs(err).max() < 5.0  # bounded over two hours
    # Unbiased: the mean error over the second hour is small against the USBL sigma.
    assert np.all(np.abs(err[n // 2 :].mean(axis=0)) < 0.5)


@pytest.fixture(scope="module")
def sim_dive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sim") / "dive"
    return simulate_dive(SimConfig(site="soquel-4", duration_s=300.0, seed=3), out)


def test_dvl_hits_lie_on_the_truth_terrain(sim_dive: Path) -> None:
    dive = read_dive(sim_dive)
    with open(sim_dive / "truth" / "truth_samples.csv") as f:
        rows = list(csv.DictReader(f))
    truth = {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}
    z = np.load(sim_dive / "truth" / "truth_terrain.npz")
    grid = HeightGrid(z["east_m"], z["north_m"], z["up_m"])
    meta = dive.meta
    body = beam_vectors_body([b.azimuth_deg for b in meta.beams], [b.tilt_deg for b in meta.beams])
    dirs = beam_directions_world(truth["heading_deg"], truth["pitch_deg"], truth["roll_deg"], body)
    pos = np.column_stack([truth["east_m"], truth["north_m"], truth["up_m"]])
    origin = pos + lever_arm_world(
        truth["heading_deg"], truth["pitch_deg"], truth["roll_deg"], meta.offset_body_m
    )
    r = dive.samples.ranges_m
    hits = origin[:, None, :] + r[:, :, None] * dirs
    ok = np.isfinite(r)
    resid = hits[ok][:, 2] - grid.height(hits[ok][:, :2])
    # Vertical residual of a slant-range error: sigma_r * |d_z| (plus slope effects).
    sigma = meta.noise.dvl_range_m + meta.noise.dvl_range_frac * r[ok]
    within = np.abs(resid) < 4 * sigma / np.cos(np.radians(30.0))
    print(f"{within.mean():.4f} of {ok.sum()} hits within 4 sigma of the truth")
    assert ok.mean() > 0.95
    assert within.mean() > 0.98  # the rest are the simulated fish (0.5%) and slope effects
    assert np.median(np.abs(resid)) < np.median(sigma)


def test_dive_has_dem_truth_and_pilot_columns(sim_dive: Path) -> None:
    dive = read_dive(sim_dive)
    assert dive.dem_path is not None and dive.dem_path.name == "dem.tif"
    assert dive.samples.pilot_heading_deg is not None and dive.samples.altitude_m is not None
    assert len(dive.samples) == 1500
    assert np.nanmedian(dive.samples.altitude_m) == pytest.approx(3.0, abs=0.5)
    # The navigation error is metres-scale, not zero and not tens of metres.
    with open(sim_dive / "truth" / "truth_samples.csv") as f:
        rows = list(csv.DictReader(f))
    e_true = np.array([float(r["east_m"]) for r in rows])
    err = dive.samples.east_m - e_true
    # Fused with USBL: below the fixes' own sigma, above zero, and a drift (correlated from one
    # sample to the next, as the navigation model's 60 s time constant makes it), not white.
    cfg = NavConfig()
    assert 0.1 < np.sqrt(np.mean(err**2)) < cfg.usbl_sigma_m
    assert np.corrcoef(err[:-1], err[1:])[0, 1] > 0.9


def test_simulate_over_a_user_dem(tmp_path: Path) -> None:
    from seaspline.io.dem import Dem, write_dem

    e = np.arange(0.0, 120.0, 2.0)
    n = np.arange(0.0, 100.0, 2.0)
    z = -40 + 0.1 * e[None, :] + 2 * np.sin(n[:, None] / 15)
    write_dem(Dem(e, n, z), tmp_path / "user.tif")
    out = simulate_dive(
        SimConfig(duration_s=60.0, seed=1), tmp_path / "dive", terrain_file=tmp_path / "user.tif"
    )
    dive = read_dive(out)
    assert dive.meta.site == "user"
    assert np.isfinite(dive.samples.ranges_m).mean() > 0.9
    # The truth is the DEM refined bicubically (plus rocks): close to it under the track.
    t = np.load(out / "truth" / "truth_terrain.npz")
    assert t["east_m"][1] - t["east_m"][0] == pytest.approx(0.25)
    mid = t["smooth_m"][len(t["north_m"]) // 2, len(t["east_m"]) // 2]
    assert mid == pytest.approx(
        -40
        + 0.1 * t["east_m"][len(t["east_m"]) // 2]
        + 2 * np.sin(t["north_m"][len(t["north_m"]) // 2] / 15),
        abs=0.05,
    )
