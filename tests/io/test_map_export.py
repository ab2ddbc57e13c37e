"""``seaspline run`` (unbounded map) -> ``seaspline export-map``: a GeoTIFF read back by
rasterio whose heights at the map's control points equal ``height()`` and whose sigmas bound
``height()``'s from above, CRS kept, data on the track and the DEM and NODATA elsewhere; and
``run --map`` seeding from the first result."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rasterio
from numpy.typing import NDArray

import seaspline
from seaspline.cli import main
from seaspline.io.map_store import load_map, read_map_snapshot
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
        # Up to 200 random cells with data: equal to height() at their centres.
        rows, cols = np.nonzero(valid)
        pick = np.random.default_rng(0).choice(len(rows), min(200, len(rows)), replace=False)
        xs, ys = rasterio.transform.xy(src.transform, rows[pick], cols[pick])
        hz, hs = m.height(np.asarray(xs), np.asarray(ys))
        np.testing.assert_allclose(z[rows[pick], cols[pick]], hz, rtol=0, atol=1e-6)
        assert np.all(s[rows[pick], cols[pick]] >= hs - 1e-9)  # an upper bound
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
        assert np.all(s[r[ok], c[ok]] >= hs - 1e-9)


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


@pytest.fixture(scope="module")
def dem_result(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 120 s clam-field-south dive replayed with the defaults (DEM init, auto spacing)."""
    root = tmp_path_factory.mktemp("export-dem")
    dive = root / "dive"
    assert main(["simulate", "--site", "clam-field-south", "--out", str(dive), "--duration-s", "120"]) == 0
    assert main(["run", str(root / "dive"), "--out", str(root / "r")]) == 0
    return root


def _cells(tif: Path) -> tuple[NDArray[np.float64], NDArray[np.float64], Any, float]:
    with rasterio.open(tif) as src:
        return src.read(1), src.read(2), src.transform, float(src.nodata)


def _track_en(dive: Path) -> NDArray[np.float64]:
    s = np.genfromtxt(dive / "samples.csv", delimiter=",", names=True)
    return np.column_stack([s["east_m"], s["north_m"]])


def test_export_holds_the_track_and_the_dem_and_nothing_else(dem_result: Path) -> None:
    dive, out = dem_result / "dive", dem_result / "map.tif"
    assert main(["export-map", str(dem_result / "r"), "--out", str(out)]) == 0
    z, s, transform, nodata = _cells(out)
    h = load_map(dem_result / "r" / "map.zarr").spacing_m
    track = _track_en(dive)
    # Every track point has data, near the truth and within its sigma.
    r, c = (np.asarray(a) for a in rasterio.transform.rowcol(transform, track[:, 0], track[:, 1]))
    inside = (r >= 0) & (r < z.shape[0]) & (c >= 0) & (c < z.shape[1])
    assert inside.all()
    zt, st = z[r, c], s[r, c]
    assert np.all(zt != nodata)
    truth = np.load(dive / "truth" / "truth_terrain.npz")
    grid = seaspline.HeightGrid(truth["east_m"], truth["north_m"], truth["smooth_m"])
    rows, cols = np.nonzero(z != nodata)
    xs, ys = (np.asarray(a) for a in rasterio.transform.xy(transform, rows, cols))
    cell_en = np.column_stack([xs, ys])
    on_track = np.asarray(rasterio.transform.xy(transform, r, c)).T
    err = zt - grid.height(on_track)
    assert np.all(np.abs(err) < 3 * st), np.abs(err / st).max()
    assert np.sqrt(np.mean(err**2)) < 0.2
    # No cell far from anything observed: each is on the DEM or near the track.
    e0, n0, e1, n1 = json.loads((dive / "dive.json").read_text())["site_box_m"]
    on_dem = (xs >= e0) & (xs <= e1) & (ys >= n0) & (ys <= n1)
    d_track = np.min(np.hypot(xs[:, None] - track[::10, 0], ys[:, None] - track[::10, 1]), axis=1)
    assert np.all(on_dem | (d_track < 3 * h)), d_track[~on_dem].max()
    # Where only the DEM prior is, the sigma is larger than on the track, and honest there:
    # the 25 cp/km lattice cannot follow the DEM (the map misses it by 0.43 m RMS there).
    far = on_dem & (d_track > 2 * h)
    dem_only = s[rows, cols][far]
    assert len(dem_only) > 100 and np.median(dem_only) > 1.2 * np.median(st)
    err_far = z[rows, cols][far] - grid.height(cell_en[far])
    assert np.mean(np.abs(err_far) < 2 * dem_only) > 0.95, np.mean(np.abs(err_far) < 2 * dem_only)
    # And no heights above the sea surface (the extrapolated plane reached +99 m).
    assert grid.height(cell_en[on_dem]).max() < 0 and z[rows, cols].max() < 0


def test_control_points_less_certain_than_the_prior_are_still_seen(dem_result: Path, tmp_path: Path) -> None:
    """Without the dive and the DEM (moved away, or a merged store) the control points say
    what was seen: those the dive changed, here inflated to 10x the prior's sigma as the full
    30 min dive's were (it counts one relock; the old rule, sigma < 0.9 sigma_z, exported
    that track as NODATA), still hold data, and the export reports their sigma (the old one
    reported the window's 0.065 m for these tiles)."""
    import shutil

    import zarr

    result = tmp_path / "r"
    shutil.copytree(dem_result / "r", result)
    run = json.loads((result / "run.json").read_text())
    run.pop("dem", None)
    run["dive"] = str(tmp_path / "moved-away")
    (result / "run.json").write_text(json.dumps(run))
    store = zarr.open_group(str(result / "map.zarr"), mode="r+")
    var, source = store["tiles/var"], store["tiles/source"]
    assert isinstance(var, zarr.Array) and isinstance(source, zarr.Array)
    v, src = np.asarray(var[...]), np.asarray(source[...])
    sigma_z = float(read_map_snapshot(result / "map.zarr")["config"]["sigma_z_m"])
    changed = (src == 2) & (np.abs(v[..., 2] / sigma_z**2 - 1) > 0.1)
    assert changed.any()
    v[..., 2] = np.where(changed, 100.0 * sigma_z**2, v[..., 2])
    var[...] = v
    out = tmp_path / "m.tif"
    assert main(["export-map", str(result), "--out", str(out)]) == 0
    z, s, transform, nodata = _cells(out)
    track = _track_en(dem_result / "dive")
    r, c = (np.asarray(a) for a in rasterio.transform.rowcol(transform, track[:, 0], track[:, 1]))
    inside = (r >= 0) & (r < z.shape[0]) & (c >= 0) & (c < z.shape[1])
    assert inside.all() and np.all(z[r, c] != nodata)
    assert np.all(s[r, c] > sigma_z)  # the inflated sigma is reported, not hidden
    # And the ground the window passed but the beams did not reach stays NODATA.
    h = float(store.attrs["spacing_m"])  # type: ignore[arg-type]
    rows, cols = np.nonzero(z != nodata)
    xs, ys = (np.asarray(a) for a in rasterio.transform.xy(transform, rows, cols))
    d_track = np.min(np.hypot(xs[:, None] - track[::10, 0], ys[:, None] - track[::10, 1]), axis=1)
    assert d_track.max() < 4 * h, d_track.max()


@pytest.mark.parametrize("name", ["x.png", "x"])
def test_export_refuses_an_output_that_is_not_a_tiff(
    dem_result: Path, name: str, capsys: pytest.CaptureFixture[str]
) -> None:
    out = dem_result / name
    assert main(["export-map", str(dem_result / "r"), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and ".tif" in err[0], err
    assert not out.exists()


def test_export_of_a_dive_folder_says_it_is_a_dive(
    dem_result: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = dem_result / "dive.tif"
    assert main(["export-map", str(dem_result / "dive"), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is a dive folder" in err[0] and "--dense" not in err[0], err
    assert not out.exists()


def _one_error_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def test_run_map_refuses_a_density_the_map_cannot_take(
    result: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The stored map keeps its lattice (20 m here); a run that said --cp-per-km 25 used to
    report 25 in its summary, metrics.json and run.json over the 50 cp/km map."""
    store = result / "r1" / "map.zarr"
    out = tmp_path / "r"
    argv = ["run", str(result / "dive"), "--init", "online", "--map", str(store), "--out", str(out)]
    assert main([*argv, "--cp-per-km", "25"]) == 2
    line = _one_error_line(capsys)
    assert "20 m (50 cp/km)" in line and "--cp-per-km 25" in line, line
    assert not out.exists()


def test_run_map_refuses_a_map_in_another_crs(
    result: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import shutil

    dive = tmp_path / "dive"
    shutil.copytree(result / "dive", dive)
    meta = json.loads((dive / "dive.json").read_text())
    meta["crs"] = "EPSG:32606"
    (dive / "dive.json").write_text(json.dumps(meta))
    out = tmp_path / "r"
    store = result / "r1" / "map.zarr"
    argv = ["run", str(dive), "--init", "online", "--cp-per-km", "50", "--map", str(store), "--out", str(out)]
    assert main(argv) == 2
    line = _one_error_line(capsys)
    assert "EPSG:32610" in line and "EPSG:32606" in line, line
    assert not out.exists()


def test_run_map_refuses_a_map_that_does_not_overlap_the_dive(
    result: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The same map moved 10 km east (its lattice origin; no run.json beside it, so no CRS)."""
    import shutil

    import zarr

    store = tmp_path / "far.zarr"
    shutil.copytree(result / "r1" / "map.zarr", store)
    root = zarr.open_group(str(store), mode="r+")
    origin = np.asarray(root.attrs["origin_en"], dtype=float)
    root.attrs["origin_en"] = [float(origin[0]) + 1.0e4, float(origin[1])]
    out = tmp_path / "r"
    argv = ["run", str(result / "dive"), "--init", "online", "--cp-per-km", "50", "--map", str(store)]
    assert main([*argv, "--out", str(out)]) == 2
    assert "does not overlap the map" in _one_error_line(capsys)
    assert not out.exists()


def test_an_online_map_exports_only_the_ground_near_the_beams(result: Path) -> None:
    """No DEM: data within half a spacing of a beam hit (the beams reach about 2 m from the
    track at 3 m altitude), NODATA on the rest of the tiles the window created."""
    out = result / "online.tif"
    assert main(["export-map", str(result / "r1"), "--out", str(out)]) == 0
    z, _, transform, nodata = _cells(out)
    h = load_map(result / "r1" / "map.zarr").spacing_m
    rows, cols = np.nonzero(z != nodata)
    assert len(rows) > 0
    xs, ys = (np.asarray(a) for a in rasterio.transform.xy(transform, rows, cols))
    track = _track_en(result / "dive")
    d_track = np.min(np.hypot(xs[:, None] - track[::5, 0], ys[:, None] - track[::5, 1]), axis=1)
    assert d_track.max() < h / 2 + 3.0, (d_track.max(), h)


def test_export_of_a_missing_folder_says_so(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["export-map", str(tmp_path / "nowhere"), "--out", str(tmp_path / "x.tif")]) == 2
    assert "no such result folder" in _one_error_line(capsys)
