"""The DEM registration (seaspline.replay.registration): it must find a known offset where the
terrain has features, recover the residual noise level it was given, ignore fish, and stay
put (with an honest sigma) where the terrain has no horizontal features."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray

from seaspline.io.dem import Dem
from seaspline.replay.registration import DemRegistration, RegistrationSettings
from seaspline.sim.terrain import spectral_field

F64 = NDArray[np.float64]


def _dem(featured: bool, rng: np.random.Generator, slope: float = 0.05) -> Dem:
    e = np.arange(0.0, 300.0, 1.0)
    n = np.arange(0.0, 300.0, 1.0)
    ee, _ = np.meshgrid(e, n)
    z = -50.0 + slope * ee
    if featured:
        z = z + 1.5 * spectral_field(z.shape, 1.0, rng, beta=2.5, corner_wavelength_m=20.0)
    return Dem(e, n, z)


#: The four beam hits around the vehicle, east/north offsets (4, 2), m.
SPREAD = np.array([[1.5, 1.5], [1.5, -1.5], [-1.5, 1.5], [-1.5, -1.5]])


def _track(k: int) -> F64:
    """The lawnmower the tests fly: the true east/north at ping ``k`` (0.5 m per ping, 200 m
    legs 10 m apart)."""
    leg, along = divmod(0.5 * k, 200.0)
    return np.array([50.0 + (along if leg % 2 == 0 else 200.0 - along), 50.0 + 10.0 * (leg % 20)])


def _run(
    dem: Dem,
    offset: F64,
    noise_m: float,
    rng: np.random.Generator,
    fish: float = 0.0,
    pings: int = 3000,
) -> DemRegistration:
    """Fly a lawnmower at 0.5 m per ping over ``dem``; hits (4 per ping, 1.5 m apart) are
    the DEM's heights in the DEM frame plus ``noise_m``, seen from navigation = DEM + offset."""
    reg = DemRegistration(dem, RegistrationSettings(sigma_h_m=2.0, sigma_z_m=1.0, walk_m_per_sqrt_s=0.0))
    for k in range(pings):
        pos_true = _track(k)
        en = pos_true + SPREAD
        z = reg._dem(en[:, 0], en[:, 1]) + noise_m * rng.standard_normal(4)
        bad = rng.uniform(size=4) < fish
        z[bad] += rng.uniform(0.5, 3.0, bad.sum())  # fish above the bottom
        hits = np.column_stack([en + offset[:2], z + offset[2]])
        reg.predict(0.2)
        reg.update(hits, pos_true + offset[:2])
    return reg


def test_finds_a_known_offset_on_featured_terrain_and_its_noise_level() -> None:
    rng = np.random.default_rng(3)
    dem = _dem(True, rng)
    offset = np.array([1.7, -1.2, 0.4])
    reg = _run(dem, offset, 0.2, rng)
    est = reg.estimate()
    assert np.linalg.norm(est.bias_m[:2] - offset[:2]) < 0.3, est.bias_m
    assert abs(est.bias_m[2] - offset[2]) < 0.1
    assert est.sigma_h_m < 0.3
    # The residual sigma it was given (0.2 m) is recovered within 20%.
    assert abs(reg.sigma_m - 0.2) < 0.04, reg.sigma_m


def test_fish_do_not_move_it() -> None:
    rng = np.random.default_rng(4)
    dem = _dem(True, rng)
    offset = np.array([-1.0, 1.5, 0.0])
    reg = _run(dem, offset, 0.1, rng, fish=0.05)
    assert np.linalg.norm(reg.estimate().bias_m[:2] - offset[:2]) < 0.3
    assert reg.stats["outliers"] > 0


def test_on_a_plane_it_stays_with_the_prior_and_says_so() -> None:
    rng = np.random.default_rng(5)
    dem = _dem(False, rng)
    # On a plane only the along-slope shift times the slope is seen (as a height offset):
    # the horizontal offset must stay near the prior mean with a prior-sized sigma.
    reg = _run(dem, np.array([0.0, 0.0, 0.0]), 0.1, rng, pings=1500)
    est = reg.estimate()
    assert np.linalg.norm(est.bias_m[:2]) < 1.0, est.bias_m
    assert est.sigma_h_m > 1.0


def test_the_residual_correlation_length_is_measured_from_the_residuals() -> None:
    """The ground differs from the DEM by a smooth field (a blurred DEM's error) plus white
    noise: the measured length must grow with the field's correlation and stay near the
    DEM cell for white residuals, and the estimate must keep an honest sigma."""
    rng = np.random.default_rng(7)
    dem = _dem(True, rng)
    lengths = {}
    for corner_m in (0.0, 60.0):
        reg = DemRegistration(dem, RegistrationSettings(sigma_h_m=2.0, sigma_z_m=1.0, walk_m_per_sqrt_s=0.0))
        field = (
            np.zeros((300, 300))
            if corner_m == 0.0
            else 0.3 * spectral_field((300, 300), 1.0, rng, beta=4.0, corner_wavelength_m=corner_m)
        )
        for k in range(2000):
            en = _track(k) + SPREAD
            ij = np.clip(np.round(en).astype(int), 0, 299)
            z = reg._dem(en[:, 0], en[:, 1]) + field[ij[:, 1], ij[:, 0]] + 0.05 * rng.standard_normal(4)
            reg.predict(0.2)
            reg.update(np.column_stack([en, z]), _track(k))
        lengths[corner_m] = reg.correlation_m
    assert lengths[0.0] <= 2.0, lengths
    assert lengths[60.0] >= 5.0 * lengths[0.0], lengths


@pytest.mark.slow  # 12.8 s: 2 x 3000 pings; a shorter run does not let 60 s of memory forget
def test_fading_memory_follows_a_changed_offset() -> None:
    """The navigation error changes by 3 m mid-run (a USBL-aided navigation settling): with
    the fading memory the estimate follows within a few memory time constants; without it,
    the accumulated likelihood pins it to the old offset."""
    errors = {}
    for memory_s in (60.0, float("inf")):
        rng = np.random.default_rng(8)
        dem = _dem(True, rng)
        reg = DemRegistration(
            dem, RegistrationSettings(sigma_h_m=3.0, sigma_z_m=1.0, walk_m_per_sqrt_s=0.0, memory_s=memory_s)
        )
        for k in range(3000):
            offset = np.array([1.5, -1.0]) if k < 1500 else np.array([-1.5, 0.5])
            en = _track(k) + SPREAD
            z = reg._dem(en[:, 0], en[:, 1]) + 0.1 * rng.standard_normal(4)
            reg.predict(0.2)
            reg.update(np.column_stack([en + offset, z]), _track(k) + offset)
        errors[memory_s] = float(np.linalg.norm(reg.estimate().bias_m[:2] - np.array([-1.5, 0.5])))
    assert errors[60.0] < 0.5, errors
    assert errors[float("inf")] > 1.0, errors


def test_a_planted_5_m_misregistration_is_recovered_within_1_m() -> None:
    """A 5 m offset (2.5 of the prior's 2 m sigmas) on featured terrain."""
    rng = np.random.default_rng(11)
    dem = _dem(True, rng)
    offset = np.array([4.0, -3.0, 0.2])
    reg = _run(dem, offset, 0.1, rng, pings=2000)
    assert np.linalg.norm(reg.estimate().bias_m[:2] - offset[:2]) < 1.0, reg.estimate().bias_m


def _drifting_run(
    dem: Dem,
    drift_percent: float,
    model_percent: float,
    rng: np.random.Generator,
    pings: int = 3000,
    max_half_cells: int = 40,
) -> tuple[DemRegistration, list[float], list[float]]:
    """Fly the lawnmower with a dead reckoning drifting by ``drift_percent`` of the distance in
    a random fixed direction from a start offset drawn from the 2 m prior; the registration
    is told ``model_percent``. Returns it with the per-ping error and NEES per dof."""
    reg = DemRegistration(
        dem,
        RegistrationSettings(
            sigma_h_m=2.0,
            sigma_z_m=1.0,
            walk_m_per_sqrt_s=0.0,
            drift_percent=model_percent,
            max_half_cells=max_half_cells,
        ),
    )
    start = 2.0 * rng.standard_normal(2)
    angle = rng.uniform(0.0, 2.0 * np.pi)
    direction = np.array([np.cos(angle), np.sin(angle)])
    errors, nees = [], []
    for k in range(pings):
        offset = start + drift_percent / 100.0 * 0.5 * k * direction  # 0.5 m per ping
        en = _track(k) + SPREAD
        z = reg._dem(en[:, 0], en[:, 1]) + 0.1 * rng.standard_normal(4)
        reg.predict(0.2)
        reg.update(np.column_stack([en + offset, z]), _track(k) + offset)
        est = reg.estimate()
        d = est.bias_m[:2] - offset
        errors.append(float(np.linalg.norm(d)))
        nees.append(float(d @ np.linalg.solve(est.covariance_m2[:2, :2], d)) / 2.0)
    return reg, errors, nees


def test_under_dead_reckoning_it_follows_the_drift_where_the_terrain_is_featured() -> None:
    """A 2 % drift over 1 km of lawnmower (20 m of drift): told the drift, the estimate stays
    within 1 m after its first minutes; with the bounded (USBL) prior it is pulled back
    toward zero and ends metres off."""
    ends = {}
    for model in (2.0, 0.0):
        rng = np.random.default_rng(12)
        _, errors, _ = _drifting_run(_dem(True, rng), 2.0, model, rng, pings=2000)
        ends[model] = errors
    assert np.max(ends[2.0][600:]) < 1.0, np.max(ends[2.0][600:])
    assert ends[0.0][-1] > 3.0, ends[0.0][-1]


@pytest.mark.slow
def test_on_a_flat_plain_under_dead_reckoning_it_stays_with_a_prior_that_widens_with_the_drift() -> None:
    """Nothing horizontal to match: the estimate stays at the prior's mean, its sigma is the
    drift model's own (the start prior plus the drift over the track flown), and the NEES per
    dof over seeds is in 0.5-2. (On a sloping plane the along-slope offset trades against the
    vertical one; docs/decisions/42-bias-under-dead-reckoning.md has what that does.)"""
    nees_end = []
    for seed in range(6):
        rng = np.random.default_rng(100 + seed)
        # A coarser grid than the default's (24 cells each way at most, not 40): the test's time.
        reg, _, nees = _drifting_run(
            _dem(False, rng, slope=0.0), 1.0, 1.0, rng, pings=1500, max_half_cells=24
        )
        nees_end.append(nees[-1])
        want = reg.prior_sigma_h_m()
        assert abs(reg.estimate().sigma_h_m / want - 1.0) < 0.25, (reg.estimate().sigma_h_m, want)
        assert np.linalg.norm(reg.estimate().bias_m[:2]) < 0.5 * want, reg.estimate().bias_m
    assert reg.stats["regridded"] >= 1
    assert 0.5 <= float(np.mean(nees_end)) <= 2.0, nees_end
