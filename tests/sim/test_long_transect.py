"""Issue 12: a 5 km simulated AUV transect over survey-scale synthetic bathymetry
(``synthetic_bathymetry``, written as a GeoTIFF and simulated over as ``seaspline simulate
--terrain FILE`` does) gets a valid command on >= 95% of bottom-locked pings after the first
swath, and no ping is off map, with the unbounded map's defaults. The dense map over a site
box around the start fails the same transect (the contrast shows the property is the
unbounded map's). Numbers: docs/results.md, "Long transect"."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from numpy.typing import NDArray

from seaspline.io.dem import read_dem, write_dem
from seaspline.io.dive import Dive, read_dive
from seaspline.replay.config import RunConfig
from seaspline.replay.metrics import angle_deg, truth_normals
from seaspline.replay.pipeline import RunResult, run_dive
from seaspline.replay.results import write_result
from seaspline.sim import SimConfig, simulate_dive
from seaspline.sim.terrain import SEAFLOOR_BETA, spectral_field, synthetic_bathymetry

pytestmark = pytest.mark.slow  # 17-21 s on 2 cores

#: The terrain: 5.3 km x 240 m of bathymetry at 1 m, the transect along its middle.
EXTENT_M = (-150.0, -120.0, 5150.0, 120.0)
#: An AUV at 20 m altitude and 1.5 m/s, a 600 kHz-like DVL (30 deg beams, 100 m range) at 3 Hz.
SPEED_M_S, ALTITUDE_M, RATE_HZ, MAX_RANGE_M = 1.5, 20.0, 3.0, 100.0


def _route() -> tuple[tuple[float, float], ...]:
    """A gently curving 5 km transect: 30 m either side of the extent's axis, 2.5 km period."""
    east = np.linspace(0.0, 5000.0, 41)
    return tuple((float(e), float(30.0 * np.sin(2 * np.pi * e / 2500.0))) for e in east)


@pytest.fixture(scope="module")
def dive(tmp_path_factory: pytest.TempPathFactory) -> Dive:
    root = tmp_path_factory.mktemp("transect")
    write_dem(synthetic_bathymetry(EXTENT_M, np.random.default_rng(7)), root / "bathymetry.tif")
    route = np.array(_route())
    length_m = float(np.sum(np.hypot(*np.diff(route, axis=0).T)))
    cfg = SimConfig(
        site="transect",
        seed=7,
        duration_s=length_m / SPEED_M_S,
        rate_hz=RATE_HZ,
        speed_m_s=SPEED_M_S,
        altitude_m=ALTITUDE_M,
        grid_spacing_m=1.0,
        dvl_max_range_m=MAX_RANGE_M,
        waypoints=_route(),
        heading_mode="track",
        pilot_lag_s=5.0,
        pilot_error_deg=2.0,
    )
    return read_dive(simulate_dive(cfg, root / "dive", terrain_file=root / "bathymetry.tif"))


def _after_first_swath(dive: Dive) -> NDArray[np.bool_]:
    """Bottom-locked pings (any beam with a range) after the first swath (the online
    initialisation's ``online_swath_s``)."""
    s = dive.samples
    locked = np.isfinite(s.ranges_m).any(axis=1)
    return np.asarray(locked & (s.t_s >= s.t_s[0] + RunConfig().online_swath_s))


def _valid(result: RunResult) -> NDArray[np.bool_]:
    return np.array([c.valid for c in result.records.spline])


def _off_map(result: RunResult) -> NDArray[np.bool_]:
    return np.array([c.off_map for c in result.records.spline])


def test_the_generated_bathymetry_has_a_seafloor_spectrum(tmp_path: Path) -> None:
    # Profile spectra of the relief fall as k^-beta between the corner and the grid scale.
    rng = np.random.default_rng(3)
    z = spectral_field((128, 8192), 1.0, rng, SEAFLOOR_BETA, corner_wavelength_m=400.0)
    power = np.mean(np.abs(np.fft.rfft(z * np.hanning(z.shape[1]), axis=1)) ** 2, axis=0)
    k = np.fft.rfftfreq(z.shape[1], 1.0)
    band = (k > 1 / 100.0) & (k < 1 / 4.0)
    slope = np.polyfit(np.log(k[band]), np.log(power[band]), 1)[0]
    print(f"profile spectrum slope {slope:.2f} (beta {SEAFLOOR_BETA})")
    assert slope == pytest.approx(-SEAFLOOR_BETA, abs=0.15)
    # A DEM goes through GeoTIFF unchanged, on the grid asked for.
    dem = synthetic_bathymetry((0.0, 0.0, 400.0, 200.0), rng, 0.5)
    write_dem(dem, tmp_path / "b.tif")
    back = read_dem(tmp_path / "b.tif")
    assert back.resolution_m == pytest.approx(0.5)
    assert np.array_equal(back.up_m[::-1] if back.north_m[0] > back.north_m[-1] else back.up_m, dem.up_m)


@pytest.fixture(scope="module")
def online(dive: Dive, tmp_path_factory: pytest.TempPathFactory) -> tuple[RunResult, dict[str, object]]:
    result = run_dive(dive, RunConfig(init="online"))
    return result, write_result(tmp_path_factory.mktemp("online"), dive, result)


def test_the_unbounded_map_commands_every_ping_of_a_5_km_transect(
    dive: Dive, online: tuple[RunResult, dict[str, object]]
) -> None:
    s = dive.samples
    track = np.column_stack([s.east_m, s.north_m])
    assert np.sum(np.hypot(*np.diff(track, axis=0).T)) >= 5000.0
    result, metrics = online
    mask = _after_first_swath(dive)
    valid = _valid(result)
    filt = metrics["filter"]
    assert isinstance(filt, dict)
    print(
        f"valid after the first swath {valid[mask].mean():.4f} of {mask.sum()}, "
        f"off map {filt['commands_off_map']}, {result.stats}"
    )
    assert mask.sum() > 0.95 * len(s)
    assert valid[mask].mean() >= 0.95
    assert filt["commands_off_map"] == 0 and not _off_map(result).any()
    # The window followed the vehicle (about one move per 80 m) and held every beam's hit.
    assert result.stats["map_window_moves"] >= 40
    assert result.stats["map_hits_outside_window"] == 0


def test_the_dense_map_over_a_site_box_loses_the_transect(dive: Dive) -> None:
    # Today's dense map over a 500 m box around the start: off map once the vehicle leaves it.
    e, n = float(dive.samples.east_m[0]), float(dive.samples.north_m[0])
    box = (e - 250.0, n - 250.0, e + 250.0, n + 250.0)
    result = run_dive(dive, RunConfig(init="online", map="dense", site_box_m=box))
    mask = _after_first_swath(dive)
    valid, off = _valid(result)[mask].mean(), _off_map(result)[mask].mean()
    # Beyond its box the dense map is off map or folded (slopes near 90 deg, flagged valid):
    # either way not a usable command. Usable = within 10 deg of the true 10 m normal.
    s = dive.samples
    true_n = truth_normals(dive.path / "truth", np.column_stack([s.east_m, s.north_m]), (10.0,))[10.0]
    normal = np.array([c.normal if c.valid else [np.nan] * 3 for c in result.records.spline])
    usable = np.nan_to_num(angle_deg(normal, true_n), nan=180.0) < 10.0
    print(f"dense over {box}: valid {valid:.4f}, off map {off:.4f}, usable {usable[mask].mean():.4f}")
    assert usable[mask].mean() < 0.2


@pytest.fixture(scope="module")
def dem_init(dive: Dive) -> RunResult:
    return run_dive(dive, RunConfig(init="dem"))


def test_the_dem_initialised_map_commands_the_transect(dive: Dive, dem_init: RunResult) -> None:
    mask = _after_first_swath(dive)
    valid = _valid(dem_init)[mask].mean()
    print(f"DEM init: valid {valid:.4f}, off map {_off_map(dem_init).sum()}, bias {dem_init.bias_m}")
    assert valid >= 0.95
    assert dem_init.stats["map_hits_outside_window"] == 0


# The bias runs away along this track (tens of metres east over 5 km; the dense filter drifts
# the same way): the window follows the vehicle's place on the effective surface P + B, so the
# drift cannot walk the vehicle off the window's edge.
def test_no_ping_of_the_dem_initialised_map_is_off_map(dem_init: RunResult) -> None:
    assert not _off_map(dem_init).any()
