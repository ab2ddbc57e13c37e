"""The built-in sites made from real surveys: each packaged grid is what sources.json says it
was cut from (shape, cell, height range, a licence and a source with its commit), and the
site's truth keeps the survey's own heights at its large scale (scipy's bicubic spline of the
grid, independent of the simulator's refinement), with the relief the simulator adds on top."""

from __future__ import annotations

import json
from importlib.resources import as_file, files

import numpy as np
import pytest
from scipy.interpolate import RectBivariateSpline

from seaspline.io.dem import read_dem
from seaspline.sim.sites import SITES, Site
from seaspline.sim.terrain import site_terrain

REAL = [s for s in SITES.values() if s.terrain_file is not None]


def test_two_real_sites_with_their_sources() -> None:
    assert len(REAL) >= 2
    sources = json.loads((files("seaspline.sim") / "data" / "sources.json").read_text())
    for site in REAL:
        meta = sources[site.name]
        assert meta["licence"] and meta["citation"] and meta["repository"]
        assert len(meta["commit"]) == 40
        assert site.terrain_file is not None
        with as_file(files("seaspline.sim") / "data" / site.terrain_file) as p:
            dem = read_dem(p)
        assert list(dem.up_m.shape) == meta["shape"]
        assert dem.resolution_m == pytest.approx(meta["cell_m"])
        np.testing.assert_allclose([np.nanmin(dem.up_m), np.nanmax(dem.up_m)], meta["up_m_range"], rtol=1e-6)
        e0, n0, e1, n1 = dem.extent_m
        assert site.extent_m == pytest.approx((e0, n0, e1, n1), abs=meta["cell_m"])


@pytest.mark.parametrize("site", REAL, ids=lambda s: s.name)
def test_a_real_sites_truth_keeps_the_surveys_heights(site: Site) -> None:
    assert site.terrain_file is not None
    with as_file(files("seaspline.sim") / "data" / site.terrain_file) as p:
        dem = read_dem(p)
    t = site_terrain(site, 0.5, np.random.default_rng(1))
    north, up = dem.north_m[::-1], dem.up_m[::-1]
    ref = RectBivariateSpline(north, dem.east_m, up, kx=3, ky=3)
    inner = (t.east_m > dem.east_m[2]) & (t.east_m < dem.east_m[-3])
    inner_n = (t.north_m > north[2]) & (t.north_m < north[-3])
    want = ref(t.north_m[inner_n], t.east_m[inner])
    np.testing.assert_allclose(t.smooth_m[np.ix_(inner_n, inner)], want, atol=1e-6)
    relief = t.up_m - t.smooth_m
    assert 0.0 < float(np.std(relief)) < 0.5  # local relief added, not a new terrain
