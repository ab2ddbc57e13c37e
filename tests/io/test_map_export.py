"""``seaspline run`` (unbounded map) -> ``seaspline export-map``: a GeoTIFF read back by
rasterio whose heights and sigmas at the map's control points equal ``height()``, CRS kept,
NODATA where the map saw nothing; and ``run --map`` seeding from the first result."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import rasterio

import seaspline
from seaspline.cli import main
from seaspline.io.map_store import load_map
from seaspline.replay.metrics import spline_heights


@pytest.fixture(scope="module")
def result(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("export")
    dive = root / "dive"
    assert main(["simulate", "--site", "clam-field-south", "--out", str(dive), "--duration-s", "120"]) == 0
    meta = json.loads((dive / "dive.json").read_text())
    meta["crs"] = "EPSG:32610"
    (dive / "dive.json").write_text(json.dumps(meta))
    # One fixed density for every run here: the seeded run keeps the stored map's lattice.
    assert main(["run", str(dive), "--out", str(root / "r1"), "--init", "online", "--cp-per-km", "50"]) == 0
    return root


def test_export_round_trip_equals_height_at_control_points(result: Path) -> None:
    out = result / "map.tif"
    assert main(["export-map", str(result / "r1"), "--out", str(out), "--resolution-m", "2.5"]) == 0
    m = load_map(result / "r1" / "map.zarr")
    with rasterio.open(out) as src:
        assert src.count == 2 and src.crs.to_string() == "EPSG:32610"
        z, s = src.read(1), src.read(2)
        nodata = src.nodata
        valid = z != nodata
        assert valid.any() and (~valid).any()  # seen cells and NODATA elsewhere
        # 200 random cells with data: equal to height() at their centres.
        rows, cols = np.nonzero(valid)
        pick = np.random.default_rng(0).choice(len(rows), 200, replace=False)
        xs, ys = rasterio.transform.xy(src.transform, rows[pick], cols[pick])
        hz, hs = m.height(np.asarray(xs), np.asarray(ys))
        np.testing.assert_allclose(z[rows[pick], cols[pick]], hz, rtol=0, atol=1e-6)
        np.testing.assert_allclose(s[rows[pick], cols[pick]], hs, rtol=0, atol=1e-6)
        assert np.all(s[valid] > 0)
    # At the default resolution (spacing / 4) the lattice's control points, tile corners
    # included (lattice index multiples of 32, the origin among them), are cell centres.
    default = result / "default.tif"
    assert main(["export-map", str(result / "r1"), "--out", str(default)]) == 0
    with rasterio.open(default) as src:
        z, s = src.read(1), src.read(2)
        h, (oe, on) = m.spacing_m, m.origin_en
        ii, jj = np.meshgrid(np.arange(-40, 41), np.arange(-40, 41))
        e, n = (oe + ii * h).ravel(), (on + jj * h).ravel()
        r, c = rasterio.transform.rowcol(src.transform, e, n)
        r, c = np.asarray(r), np.asarray(c)
        ok = (r >= 0) & (r < src.height) & (c >= 0) & (c < src.width)
        ok[ok] &= z[r[ok], c[ok]] != src.nodata
        assert ok[(ii.ravel() == 0) & (jj.ravel() == 0)].all(), "the tile corner at the origin has data"
        hz, hs = m.height(e[ok], n[ok])
        np.testing.assert_allclose(z[r[ok], c[ok]], hz, rtol=0, atol=1e-6)
        np.testing.assert_allclose(s[r[ok], c[ok]], hs, rtol=0, atol=1e-6)


def test_export_without_a_map_is_a_clear_error(result: Path, tmp_path: Path) -> None:
    assert (
        main(
            [
                "run",
                str(result / "dive"),
                "--out",
                str(tmp_path / "d"),
                "--init",
                "online",
                "--dense",
                "--cp-per-km",
                "50",
            ]
        )
        == 0
    )
    assert main(["export-map", str(tmp_path / "d"), "--out", str(tmp_path / "x.tif")]) == 2
    assert not (tmp_path / "x.tif").exists()


def _initial_map_error(result: Path, dive: Path) -> float:
    """RMS height error (m) of a result's initial map under the true track."""
    z = np.load(result / "map.npz")
    init = seaspline.SplineSurface(
        z["knots_u"], z["knots_v"], z["initial_control_points"], degree=int(z["degree"])
    )
    truth = np.load(dive / "truth" / "truth_terrain.npz")
    grid = seaspline.HeightGrid(truth["east_m"], truth["north_m"], truth["smooth_m"])
    track = np.genfromtxt(dive / "truth" / "truth_samples.csv", delimiter=",", names=True)
    en = np.column_stack([track["east_m"], track["north_m"]])[::10]
    return float(np.sqrt(np.nanmean((spline_heights(init, en) - grid.height(en)) ** 2)))


def test_a_second_run_seeded_with_the_first_map_starts_closer(result: Path) -> None:
    dive = result / "dive"
    args = ["run", str(dive), "--init", "online", "--cp-per-km", "50", "--set", "online_swath_s=5"]
    assert main([*args, "--out", str(result / "fresh")]) == 0
    assert main([*args, "--out", str(result / "seeded"), "--map", str(result / "r1" / "map.zarr")]) == 0
    # Before its first update the seeded map already is the first dive's map over the track;
    # the fresh one is the online plane.
    fresh, seeded = _initial_map_error(result / "fresh", dive), _initial_map_error(result / "seeded", dive)
    assert seeded < 0.5 * fresh, (seeded, fresh)
    assert main([*args, "--out", str(result / "x"), "--map", str(result / "r1" / "map.zarr"), "--dense"]) == 2


def test_a_box_exports_the_same_cells_as_the_whole_map_there(result: Path) -> None:
    whole, boxed = result / "whole-5m.tif", result / "boxed-5m.tif"
    assert main(["export-map", str(result / "r1"), "--out", str(whole), "--resolution-m", "5"]) == 0
    with rasterio.open(whole) as src:
        z_all, transform_all = src.read(), src.transform
        # A box over the middle of the whole raster, with edges between cell centres.
        left, top = transform_all.c, transform_all.f
        e0, e1 = left + 0.3 * src.width * 5 + 1.0, left + 0.6 * src.width * 5 + 2.0
        n1, n0 = top - 0.3 * src.height * 5 - 1.0, top - 0.7 * src.height * 5 - 2.0
    argv = ["export-map", str(result / "r1"), "--out", str(boxed), "--resolution-m", "5"]
    assert main([*argv, "--box", str(e0), str(n0), str(e1), str(n1)]) == 0
    with rasterio.open(boxed) as src:
        z_box, t = src.read(), src.transform
        assert src.crs.to_string() == "EPSG:32610"
        # Every cell centre inside the box, and the box's cells are the whole raster's.
        xs, ys = rasterio.transform.xy(t, [0, src.height - 1], [0, src.width - 1])
        assert e0 <= xs[0] and xs[1] <= e1 and n0 <= ys[1] and ys[0] <= n1
        assert xs[0] - 5 < e0 and e1 < xs[1] + 5 and ys[1] - 5 < n0 and n1 < ys[0] + 5
        r, c = rasterio.transform.rowcol(transform_all, xs[0], ys[0])
        np.testing.assert_array_equal(z_box, z_all[:, r : r + src.height, c : c + src.width])


@pytest.mark.parametrize(
    "box,message",
    [
        (["10", "0", "0", "10"], "EAST0 < EAST1"),
        (["1e7", "1e7", "1.1e7", "1.1e7"], "holds no cell of the map"),
    ],
)
def test_a_box_outside_the_map_or_inside_out_is_refused(
    result: Path, box: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    out = result / "never.tif"
    assert main(["export-map", str(result / "r1"), "--out", str(out), "--box", *box]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert not out.exists()
