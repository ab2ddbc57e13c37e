"""DEM round trips through GeoTIFF and ESRI ASCII (with CRS), nodata, depth conversion,
reprojection of geographic grids to UTM."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from seaspline.errors import DemError
from seaspline.io.dem import Dem, read_dem, utm_crs_for, write_dem


def dem() -> Dem:
    e = np.arange(500000.0, 500200.0, 5.0) + 2.5
    n = np.arange(4100000.0, 4100150.0, 5.0)[::-1] + 2.5
    z = -50 + 0.1 * (e[None, :] - e[0]) + 0.05 * (n[:, None] - n[-1])
    z[3, 4] = np.nan
    return Dem(e, n, z, "EPSG:32610")


@pytest.mark.parametrize("ext", ["tif", "asc"])
def test_round_trip_keeps_grid_values_nodata_and_crs(tmp_path: Path, ext: str) -> None:
    d = dem()
    path = tmp_path / f"dem.{ext}"
    write_dem(d, path)
    r = read_dem(path)
    assert r.crs == "EPSG:32610"
    np.testing.assert_allclose(r.east_m, d.east_m)
    np.testing.assert_allclose(r.north_m, d.north_m)
    np.testing.assert_allclose(r.up_m, d.up_m, atol=1e-6, equal_nan=True)
    assert np.isnan(r.up_m[3, 4])
    assert not list(tmp_path.glob(".*tmp*"))  # no temporary left behind


def test_depth_positive_is_converted_and_flagged(tmp_path: Path) -> None:
    d = dem()
    write_dem(Dem(d.east_m, d.north_m, -d.up_m, d.crs), tmp_path / "depth.tif")
    r = read_dem(tmp_path / "depth.tif", depth_positive=True)
    assert r.converted_from_depth
    np.testing.assert_allclose(r.up_m, d.up_m, equal_nan=True)


def test_geographic_grid_is_reprojected_to_utm(tmp_path: Path) -> None:
    lon = np.linspace(-122.01, -121.99, 41)
    lat = np.linspace(36.81, 36.79, 41)
    z = -100 + 0.0 * lon[None, :] + 1000 * (lat[:, None] - 36.79)
    write_dem(Dem(lon, lat, z, "EPSG:4326"), tmp_path / "geo.tif")
    r = read_dem(tmp_path / "geo.tif", to_utm=True)
    assert r.crs == utm_crs_for(-122.0, 36.8) == "EPSG:32610"
    assert 580000 < r.east_m.mean() < 590000 and 4070000 < r.north_m.mean() < 4080000
    # Elevation rises 1000 m per degree of latitude (about 111 km): 9 mm per metre north.
    ok = np.isfinite(r.up_m)
    slope = np.polyfit(np.meshgrid(r.east_m, r.north_m)[1][ok], r.up_m[ok], 1)[0]
    assert slope == pytest.approx(1000 / 111_000, rel=0.02)


def test_bad_files(tmp_path: Path) -> None:
    with pytest.raises(DemError, match="no such file"):
        read_dem(tmp_path / "none.tif")
    (tmp_path / "junk.tif").write_bytes(b"not a tiff")
    with pytest.raises(DemError, match="cannot read raster"):
        read_dem(tmp_path / "junk.tif")
    with pytest.raises(DemError, match="unknown DEM extension"):
        write_dem(dem(), tmp_path / "dem.xyz")
