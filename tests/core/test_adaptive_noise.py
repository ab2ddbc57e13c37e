"""The filter's adaptive relief noise (settings ``noise_adapt_rate``, ``relief_sigma_m``,
``relief_correlation_m``): over a flat floor with a known white relief under each beam hit
and a known, modelled range noise, the estimate must recover the relief within 20%, must
stay near zero when there is no relief however large the (modelled) range noise is, and
must not be inflated by a tail of gross outliers (fish) the way matching the mean would."""

from __future__ import annotations

import numpy as np
import pytest

from seaspline import InvalidInputError, SplineTerrainFilter, plane_spline

TILT = np.radians(30.0)


def _beam_fan() -> np.ndarray:
    """Four beams 30 deg off vertical, world frame (4, 3)."""
    az = np.radians([45.0, 135.0, 225.0, 315.0])
    return np.column_stack([np.sin(TILT) * np.sin(az), np.sin(TILT) * np.cos(az), -np.full(4, np.cos(TILT))])


def _track(k: int, up_m: float) -> np.ndarray:
    """Ping k's position: 0.2 m per ping along lines 10 m apart over the floor."""
    s = 0.2 * k
    return np.array([50.0 + s % 300.0, 50.0 + 10.0 * (s // 300.0), up_m])


def _flat_floor_filter(**settings: float) -> SplineTerrainFilter:
    """A filter over the flat floor at -50 m that knows its height closely (the noise is
    what is estimated) and gates nothing."""
    surface = plane_spline([0.0, 0.0, 400.0, 400.0], 25.0, [0.0, 0.0, 1.0], [0.0, 0.0, -50.0])
    base = dict(sigma_xy_m=0.0, sigma_z_m=0.5, sigma_bias_m=0.0, noise_adapt_rate=0.002, gate_chi2=1e9)
    return SplineTerrainFilter(surface, base | settings)


def _relief_estimate(
    relief_m: float,
    range_sigma_m: float,
    seed: int,
    pings: int = 4000,
    floor_m: float = 0.0,
    fish: float = 0.0,
) -> float:
    rng = np.random.default_rng(seed)
    f = _flat_floor_filter(
        range_sigma_m=range_sigma_m,
        position_sigma_m=0.02,
        relief_sigma_m=floor_m,
        relief_correlation_m=0.0,
    )
    dirs = _beam_fan()
    for k in range(pings):
        pos = _track(k, -47.0)
        # Ground under each beam: the plane plus white relief; the range along the beam.
        ground = -50.0 + relief_m * rng.standard_normal(4)
        ranges = (pos[2] - ground) / np.cos(TILT) + range_sigma_m * rng.standard_normal(4)
        short = rng.uniform(size=4) < fish
        ranges[short] *= rng.uniform(0.2, 0.7, short.sum())  # echoes off fish
        f.update(pos, dirs, ranges)
    return f.relief_sigma_m


@pytest.mark.parametrize("relief_m", [0.15, 0.4])
def test_recovers_a_known_relief_within_20_percent(relief_m: float) -> None:
    est = _relief_estimate(relief_m, 0.03, seed=1)
    assert abs(est - relief_m) <= 0.2 * relief_m, est


def test_a_tail_of_fish_does_not_inflate_it() -> None:
    # 5% of the echoes from fish at 20-70% of the range: the median is unmoved by them.
    est = _relief_estimate(0.15, 0.03, seed=3, fish=0.05)
    assert abs(est - 0.15) <= 0.2 * 0.15, est


def test_range_noise_is_not_mistaken_for_relief() -> None:
    # 0.2 m of (modelled) range noise and no relief: the estimate stays small.
    est = _relief_estimate(0.0, 0.2, seed=2)
    assert est < 0.05, est
    # relief_sigma_m is the adaptive estimate's lower bound.
    floored = _relief_estimate(0.0, 0.2, seed=2, pings=500, floor_m=0.1)
    assert 0.1 <= floored < 0.12, floored


def test_fixed_when_the_rate_is_zero() -> None:
    surface = plane_spline([0.0, 0.0, 100.0, 100.0], 25.0, [0.0, 0.0, 1.0], [0.0, 0.0, -50.0])
    f = SplineTerrainFilter(surface, relief_sigma_m=0.3)
    f.update([50.0, 50.0, -47.0], [[0.0, 0.0, -1.0]], [3.5])
    assert f.relief_sigma_m == pytest.approx(0.3)
    with pytest.raises(InvalidInputError, match="noise_adapt_rate"):
        SplineTerrainFilter(surface, noise_adapt_rate=1.5)


def test_an_overstated_navigation_noise_is_scaled_down_to_the_true_level() -> None:
    # Stated position sigma 0.3 m, true 0.05 m (white, per beam), no relief: with
    # ``noise_scale_min`` below 1 the estimate scales the stated noise until the normalised
    # innovations are standard; the implied normal noise sigma must be the true one within 20%
    # and the NIS mean of the last pings within 0.8-1.2.
    rng = np.random.default_rng(4)
    range_sigma_m, stated_m, true_m = 0.03, 0.3, 0.05
    f = _flat_floor_filter(
        range_sigma_m=range_sigma_m, position_sigma_m=stated_m, relief_sigma_m=0.0, noise_scale_min=0.01
    )
    dirs = _beam_fan()
    nis: list[float] = []
    for k in range(6000):
        pos = _track(k, -47.0)
        # The vehicle is truly true_m off vertically, independently per beam.
        offset_m = true_m * rng.standard_normal(4)
        ranges = (3.0 + offset_m) / np.cos(TILT) + range_sigma_m * rng.standard_normal(4)
        rep = f.update(pos, dirs, ranges)
        if k >= 5000:
            nis.extend(rep.nis.tolist())

    def along_normal(p: float) -> float:
        return float(np.sqrt((range_sigma_m * np.cos(TILT)) ** 2 + p**2))

    implied = f.noise_scale * along_normal(stated_m)
    truth = along_normal(true_m)
    assert abs(implied - truth) <= 0.2 * truth, (f.noise_scale, implied, truth)
    assert 0.8 <= float(np.mean(nis)) <= 1.2, np.mean(nis)
    # At the default (noise_scale_min 1) the stated noise stands.
    g = _flat_floor_filter(range_sigma_m=range_sigma_m, position_sigma_m=stated_m, relief_sigma_m=0.0)
    for _ in range(200):
        g.update([50.0, 50.0, -47.0], dirs, np.full(4, 3.0 / np.cos(TILT)))
    assert g.noise_scale == 1.0


def test_a_gauss_markov_bias_decays_to_its_stationary_sigma() -> None:
    surface = plane_spline([0.0, 0.0, 100.0, 100.0], 25.0, [0.0, 0.0, 1.0], [0.0, 0.0, -50.0])
    f = SplineTerrainFilter(surface, sigma_bias_m=0.5, bias_time_constant_s=60.0)
    f.set_bias([2.0, -1.0, 0.5])
    n = f.covariance().shape[0]
    var0 = f.covariance()[n - 3, n - 3]
    for _ in range(300):
        f.predict(0.2)  # 60 s: one time constant
    phi = np.exp(-1.0)
    assert np.allclose(f.bias, np.array([2.0, -1.0, 0.5]) * phi, rtol=1e-9)
    expected = phi**2 * var0 + (1 - phi**2) * 0.25
    assert f.covariance()[n - 3, n - 3] == pytest.approx(expected, rel=1e-9)
