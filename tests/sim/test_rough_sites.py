"""The rough built-in sites have the terrain their summaries promise: the reef 1-5 m of relief
at 2-10 m scale on a gentle slope, the canyon wall 30-40 deg with gullies, the sediment plain
2-5 deg with sparse metre-scale boulders. Measured on the generated truth, three seeds each."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter

from seaspline.sim.sites import get_site
from seaspline.sim.terrain import Terrain, procedural_terrain


def _terrain(site: str, seed: int) -> Terrain:
    # A 120 m square of the site at 0.25 m is enough to measure its statistics.
    return procedural_terrain(site, (60.0, 60.0, 180.0, 180.0), 0.25, np.random.default_rng(seed))


def _regional_slope_deg(t: Terrain) -> float:
    ee, nn = np.meshgrid(t.east_m, t.north_m)
    a = np.column_stack([ee.ravel(), nn.ravel(), np.ones(ee.size)])
    coef = np.linalg.lstsq(a, t.up_m.ravel(), rcond=None)[0]
    return float(np.degrees(np.arctan(np.hypot(coef[0], coef[1]))))


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_rocky_reef_has_metres_of_relief_at_2_to_10_m(seed: int) -> None:
    t = _terrain("rocky-reef", seed)
    assert 2.0 <= _regional_slope_deg(t) <= 4.5
    # Band 2-10 m: the terrain smoothed at 1 m minus smoothed at 10 m.
    px = 1.0 / t.spacing_m
    band = gaussian_filter(t.smooth_m, 0.5 * px) - gaussian_filter(t.smooth_m, 5.0 * px)
    peak_to_trough = np.percentile(band, 99) - np.percentile(band, 1)
    assert 1.0 <= peak_to_trough <= 5.0, peak_to_trough


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_canyon_wall_dips_30_to_40_deg_with_gullies(seed: int) -> None:
    t = _terrain("canyon-wall", seed)
    assert 30.0 <= _regional_slope_deg(t) <= 40.0
    # Gullies: across the wall (east), heights detrended along the dip vary by metres.
    across = t.smooth_m - 0.70 * t.north_m[:, None]
    depth = np.percentile(across, 95, axis=1) - np.percentile(across, 5, axis=1)
    assert np.median(depth) >= 2.5


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_sediment_plain_is_gentle_with_sparse_boulders(seed: int) -> None:
    t = _terrain("sediment-plain", seed)
    assert 2.0 <= _regional_slope_deg(t) <= 5.0
    rocks = t.up_m - t.smooth_m
    # Boulders: isolated bumps over 0.5 m, covering well under 5% of the floor.
    tall = rocks > 0.5
    assert 0.0005 < tall.mean() < 0.05, tall.mean()


def test_rough_sites_are_registered() -> None:
    for name in ("rocky-reef", "canyon-wall", "sediment-plain"):
        site = get_site(name)
        assert site.extent_m[2] > site.extent_m[0]
