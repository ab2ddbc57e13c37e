"""Export an unbounded map (a result's ``map.zarr``) as a GeoTIFF that GIS tools read: band 1
elevation (up, m), band 2 its one-sigma (m), NODATA (-9999) where neither the dive nor the
DEM saw the ground, in the dive's CRS (none for a simulated dive without one).

A cell holds data when its centre lies on a valid cell of the run's DEM (run.json ``dem``), or
within half a control-point spacing of a beam hit of the dive (run.json ``dive``), or of a
sounding of a range sensor of the dive (dive.json ``sensors``) whose rays the replay used
(metrics.json ``sensors.<id>.used`` > 0; a result whose replay read no sensor, none). For a map
store without its dive (a merged one) the control points decide instead: the nearest one was
seen when its height variance given B differs from the prior's by more than 10% (less: the
beams; more: a relock), and it is the DEM's when it is still the DEM prior; that rule reaches
further from the track (through the prior's correlation: up to 8 spacings on the river log).
Elsewhere the map's heights are the fallback plane or the window's extrapolation, ground
nobody saw (docs/decisions/36-map-export-ground-seen.md, 2026-12-24). The sigma
is an upper bound: each of the 4 x 4 control points' sigma, with its horizontal variance
through the local slope, summed with the spline weights as if fully correlated, plus the
bias's part; where only the DEM saw the ground, the map's miss of the DEM in quadrature (the
lattice cannot follow finer relief). Cells are centred on a grid of ``resolution_m`` aligned
to the map's lattice origin, so the lattice's control points (tile corners included) fall on
cell centres; without ``box_m`` the raster is cropped to the cells with data."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from seaspline.errors import MapStoreError, SettingsError
from seaspline.io.atomic import atomic_path
from seaspline.io.dem import Dem
from seaspline.io.map_store import load_map, read_map_snapshot

NODATA = -9999.0
#: Without the dive's beams, a control point counts as seen when its height variance (given
#: B) differs from the prior's by more than this fraction (less: beams; more: a relock).
SEEN_VARIANCE_CHANGE = 0.1
#: The GeoTIFF names ``--out`` may have.
SUFFIXES = (".tif", ".tiff")

F64 = NDArray[np.float64]


def _run_json(result: Path) -> dict[str, Any] | None:
    try:
        run = json.loads((result / "run.json").read_text())
    except (OSError, ValueError):
        return None
    return run if isinstance(run, dict) else None


def _dive_crs(run: dict[str, Any] | None) -> str | None:
    """The CRS of the dive a result was made from (run.json names the dive), if it has one."""
    if run is None:
        return None
    try:
        crs = json.loads((Path(run["dive"]) / "dive.json").read_text()).get("crs")
    except (OSError, KeyError, TypeError, ValueError, AttributeError):
        return None
    return None if crs is None else str(crs)


def _store_crs(store: Path) -> str | None:
    """The CRS a merged map store names (attribute ``crs``), if any."""
    import zarr

    crs = zarr.open_group(str(store), mode="r").attrs.get("crs")
    return None if crs is None else str(crs)


def _no_map(result: Path, run: dict[str, Any] | None) -> MapStoreError:
    """The error for a folder without a map store, naming what the folder is."""
    if not result.exists():
        return MapStoreError(f"{result}: no such result folder or map store")
    if (result / "dive.json").is_file() and (result / "samples.csv").is_file():
        return MapStoreError(
            f"{result} is a dive folder, not a result: replay it first "
            f"(seaspline run {result} --out RESULT), then export RESULT"
        )
    if run is not None and isinstance(run.get("config"), dict) and run["config"].get("map") == "dense":
        return MapStoreError(
            f"{result}: run with --dense, which keeps no map.zarr; export needs the unbounded map"
        )
    return MapStoreError(f"{result}: no map.zarr (neither a result of seaspline run nor a map store)")


def _dem_at(dem: Dem, east: F64, north: F64) -> F64:
    """The DEM's nearest cell (len(north), len(east)), m, under each cell centre; NaN off the
    DEM or on its nodata."""
    out = np.full((len(north), len(east)), np.nan)
    if len(dem.east_m) < 2 or len(dem.north_m) < 2:
        return out
    de, dn = float(dem.east_m[1] - dem.east_m[0]), float(dem.north_m[1] - dem.north_m[0])
    ci = np.rint((east - dem.east_m[0]) / de).astype(np.int64)
    rj = np.rint((north - dem.north_m[0]) / dn).astype(np.int64)
    ok_c = (ci >= 0) & (ci < len(dem.east_m))
    ok_r = (rj >= 0) & (rj < len(dem.north_m))
    out[np.ix_(ok_r, ok_c)] = dem.up_m[np.ix_(rj[ok_r], ci[ok_c])]
    return out


def _beam_hits_en(run: dict[str, Any] | None, result: Path) -> F64 | None:
    """(east, north) (k, 2), m, of every valid beam hit of the dive a result names, and of the
    soundings of its range sensors that the replay used (:func:`_sensors_used`); None when the
    dive cannot be read."""
    from seaspline.errors import SeasplineError
    from seaspline.io.dive import read_dive

    if run is None or not isinstance(run.get("dive"), str):
        return None
    try:
        dive = read_dive(run["dive"])
    except (SeasplineError, OSError):
        return None
    geo = dive.beam_geometry()
    r = dive.samples.ranges_m
    hits = geo.dvl_position_m[:, None, :2] + r[..., None] * geo.directions[..., :2]
    ok = np.isfinite(hits).all(axis=-1) & (r > 0)
    out = [np.asarray(hits[ok], dtype=float)]
    for sensor_id in _sensors_used(result):
        try:
            sensor = next(s for s in dive.sensors if s.meta.id == sensor_id)
            points = sensor.data.points_m()[..., :2].reshape(-1, 2)
        except (StopIteration, SeasplineError, OSError):
            continue
        out.append(np.asarray(points[np.isfinite(points).all(axis=-1)], dtype=float))
    return np.concatenate(out)


def _sensors_used(result: Path) -> list[str]:
    """The range sensors (dive.json ``sensors``) whose rays the replay put into the map: those
    with ``used`` > 0 in the result's metrics.json ``sensors`` (a replay that read no sensor
    writes none, and then the sensor's soundings saw nothing of this map)."""
    try:
        tallies = json.loads((result / "metrics.json").read_text()).get("sensors")
    except (OSError, ValueError, AttributeError):
        return []
    if not isinstance(tallies, dict):
        return []
    return [
        str(k)
        for k, v in tallies.items()
        if isinstance(v, dict) and isinstance(v.get("used"), int | float) and v["used"] > 0
    ]


def _near(points_en: F64, east: F64, north: F64, radius_m: float) -> NDArray[np.bool_]:
    """True (n,) where (``east``, ``north``) (n,) lies within ``radius_m`` of a point of
    ``points_en`` (k, 2)."""
    from scipy.spatial import cKDTree

    if len(points_en) == 0:
        return np.zeros(east.shape, dtype=bool)
    d, _ = cKDTree(points_en).query(np.column_stack([east, north]), distance_upper_bound=radius_m)
    return np.asarray(np.isfinite(d), dtype=bool)


def _bspline_weights(f: F64) -> tuple[NDArray[np.int64], F64]:
    """First of the 4 control points under lattice coordinates ``f`` (n,) and their uniform
    cubic B-spline weights (n, 4)."""
    base = np.floor(f)
    t = f - base
    w = np.stack(
        [
            (1 - t) ** 3 / 6,
            (3 * t**3 - 6 * t**2 + 4) / 6,
            (-3 * t**3 + 3 * t**2 + 3 * t + 1) / 6,
            t**3 / 6,
        ],
        axis=-1,
    )
    return base.astype(np.int64) - 1, w


def export_geotiff(
    result: Path,
    out: Path,
    resolution_m: float | None = None,
    box_m: tuple[float, float, float, float] | None = None,
) -> str:
    """Write ``out`` (GeoTIFF, ``.tif``/``.tiff``) from ``result``/map.zarr (or the map store
    ``result``); returns a one-line summary.

    Parameters
    ----------
    resolution_m
        Cell size, m (default the map's spacing / 4).
    box_m
        (east0, north0, east1, north1), m, in the map's frame (the dive's CRS): only the cells
        whose centres fall inside; default the cells with data (the map grows tiles wherever
        its window passed, so a short dive's tiles span far more than its track).
    """
    from rasterio.io import MemoryFile
    from rasterio.transform import from_origin

    if out.suffix.lower() not in SUFFIXES:
        raise SettingsError(f"--out {out}: export-map writes a GeoTIFF; name it .tif or .tiff")
    # A result folder, or a map store itself (e.g. one written by `seaspline batch merge-maps`).
    direct = (result / "zarr.json").is_file() and (result / "tiles").is_dir()
    store = result if direct else result / "map.zarr"
    run = None if direct else _run_json(result)
    if not store.exists():
        raise _no_map(result, run)
    snap = read_map_snapshot(store)
    m = load_map(store)
    h = m.spacing_m
    res = resolution_m if resolution_m is not None else h / 4.0
    if not (np.isfinite(res) and res > 0):
        raise MapStoreError(f"--resolution-m must be positive, got {res}")
    keys = np.asarray(snap["tile_keys"], dtype=np.int64).reshape(-1, 2)
    if len(keys) == 0:
        raise MapStoreError(f"{store}: the map has no tiles")
    source = np.asarray(snap["tile_source"])
    t = source.shape[-1]
    # Every stored control point on one dense lattice block (row j, column i), NaN where no tile.
    ti0, tj0 = int(keys[:, 0].min()), int(keys[:, 1].min())
    nti, ntj = int(keys[:, 0].max()) - ti0 + 1, int(keys[:, 1].max()) - tj0 + 1
    i_min, j_min = ti0 * t, tj0 * t
    var = np.full((ntj * t, nti * t, 3), np.nan)
    gain = np.zeros((ntj * t, nti * t, 3, 3))
    src = np.full((ntj * t, nti * t), 255, dtype=np.uint8)
    for k, (ti, tj) in enumerate(keys):
        tile_rows = slice((tj - tj0) * t, (tj - tj0 + 1) * t)
        tile_cols = slice((ti - ti0) * t, (ti - ti0 + 1) * t)
        var[tile_rows, tile_cols] = snap["tile_var"][k]
        gain[tile_rows, tile_cols] = snap["tile_gain"][k]
        src[tile_rows, tile_cols] = source[k]
    cfg = snap["config"]
    prior_var_z = float(cfg["sigma_z_m"]) ** 2
    ratio = np.nan_to_num(var[..., 2] / prior_var_z, nan=1.0) if prior_var_z > 0 else np.ones(src.shape)
    seen = (src == 2) & (np.abs(ratio - 1.0) > SEEN_VARIANCE_CHANGE)
    prior_pt = src == 1
    # Stored control points' lattice extent, less the outermost spacing.
    present = np.nonzero(src != 255)
    jj_all, ii_all = present[0] + j_min, present[1] + i_min
    o_e, o_n = m.origin_en
    step = h / res
    c0 = int(np.ceil((ii_all.min() + 1) * step))
    c1 = int(np.floor((ii_all.max() - 1) * step))
    r0 = int(np.ceil((jj_all.min() + 1) * step))
    r1 = int(np.floor((jj_all.max() - 1) * step))
    if box_m is not None:
        e0, n0, e1, n1 = box_m
        if not (all(np.isfinite(box_m)) and e0 < e1 and n0 < n1):
            raise SettingsError(
                f"--box must be EAST0 NORTH0 EAST1 NORTH1 with EAST0 < EAST1 and NORTH0 < NORTH1, got {box_m}"
            )
        tiles = (o_e + c0 * res, o_n + r0 * res, o_e + c1 * res, o_n + r1 * res)
        c0, c1 = max(c0, int(np.ceil((e0 - o_e) / res))), min(c1, int(np.floor((e1 - o_e) / res)))
        r0, r1 = max(r0, int(np.ceil((n0 - o_n) / res))), min(r1, int(np.floor((n1 - o_n) / res)))
        if c0 > c1 or r0 > r1:
            raise SettingsError(
                f"--box {box_m} holds no cell of the map, whose cells span "
                f"east {tiles[0]:.1f}..{tiles[2]:.1f}, north {tiles[1]:.1f}..{tiles[3]:.1f} m"
            )
    bias = np.asarray(snap["state"], dtype=float)[-3:]
    hits = _beam_hits_en(run, result)
    # The run's DEM (a moved or deleted one: the control points' sources instead).
    dem_file = run.get("dem") if run is not None else None
    use_dem_file = isinstance(dem_file, str) and Path(dem_file).is_file()
    dem = None
    if use_dem_file:
        from seaspline.io.dem import read_dem_window

        tiles_box = (o_e + c0 * res, o_n + r0 * res, o_e + c1 * res, o_n + r1 * res)
        dem = read_dem_window(Path(str(dem_file)), tiles_box)
    # Control points that decide (without the dive: seen; without the DEM file: prior).
    cp_seen = seen if hits is None else np.zeros_like(seen)
    cp_dem = prior_pt if not use_dem_file else np.zeros_like(prior_pt)
    if box_m is None:
        # Only the cells that can hold data are evaluated: the tiles span far more.
        parts = []
        if hits is not None and len(hits):
            parts.append((*(hits.min(axis=0) - h / 2), *(hits.max(axis=0) + h / 2)))
        if dem is not None:
            d0, dn0, d1, dn1 = dem.extent_m
            pad = dem.resolution_m
            parts.append((d0 - pad, dn0 - pad, d1 + pad, dn1 + pad))
        if (cp_seen | cp_dem).any():
            jj, ii = np.nonzero(cp_seen | cp_dem)
            e_at = o_e + bias[0] + (ii + i_min) * h
            n_at = o_n + bias[1] + (jj + j_min) * h
            parts.append((e_at.min() - h, n_at.min() - h, e_at.max() + h, n_at.max() + h))
        if parts:
            ext = np.array(parts)
            c0 = max(c0, int(np.floor((ext[:, 0].min() - o_e) / res)))
            c1 = min(c1, int(np.ceil((ext[:, 2].max() - o_e) / res)))
            r0 = max(r0, int(np.floor((ext[:, 1].min() - o_n) / res)))
            r1 = min(r1, int(np.ceil((ext[:, 3].max() - o_n) / res)))
        if c0 > c1 or r0 > r1:
            c1, r1 = c0, r0  # nothing can hold data: one NODATA cell
    cols = np.arange(c0, c1 + 1)
    rows = np.arange(r1, r0 - 1, -1)  # north-up: first row northernmost
    east = o_e + cols * res
    north = o_n + rows * res
    ee, nn = np.meshgrid(east, north)
    e_all, n_all = ee.ravel(), nn.ravel()
    # The map's control points under each cell (the map's frame: navigation minus B).
    fi = (e_all - bias[0] - o_e) / h
    fj = (n_all - bias[1] - o_n) / h
    nearest = (np.rint(fj).astype(np.int64) - j_min, np.rint(fi).astype(np.int64) - i_min)
    inside = (nearest[0] >= 0) & (nearest[0] < src.shape[0]) & (nearest[1] >= 0) & (nearest[1] < src.shape[1])
    near = (np.clip(nearest[0], 0, src.shape[0] - 1), np.clip(nearest[1], 0, src.shape[1] - 1))
    # Half a spacing: further out the spline leans on control points no beam reached (on the
    # river log, cells 5-10 m from the hits of its 10 m lattice reached 7.6 m above the water).
    seen_cell = _near(hits, e_all, n_all, h / 2) if hits is not None else inside & cp_seen[near]
    # No valid DEM cell under the tiles, or no DEM file: the prior points (none with the file).
    dem_up = _dem_at(dem, east, north).ravel() if dem is not None else np.full(e_all.shape, np.nan)
    dem_cell = np.isfinite(dem_up) if dem is not None else inside & cp_dem[near]
    # Heights and sigmas of the cells with data only.
    cells = np.flatnonzero(seen_cell | dem_cell)
    ek, nk = e_all[cells], n_all[cells]
    zk, _ = m.height(ek, nk)
    # The slope at each cell, central differences over an eighth of the spacing (from the map
    # itself, so a cell's sigma does not depend on the raster's extent).
    d = h / 8.0
    slope_e = (m.height(ek + d, nk)[0] - m.height(ek - d, nk)[0]) / (2 * d)
    slope_n = (m.height(ek, nk + d)[0] - m.height(ek, nk - d)[0]) / (2 * d)
    slope = np.column_stack([np.nan_to_num(slope_e), np.nan_to_num(slope_n)])
    sk = _sigma_bound(fi[cells], fj[cells], slope, var, gain, _bias_cov(snap), (i_min, j_min))
    # Where only the DEM saw the ground the map is its fit on the lattice, and the fit's miss
    # of the DEM is error the covariance does not carry (on the 30 min clam-field-south dive
    # at 25 cp/km: 0.54 m RMS against the DEM's own 0.09 m against the truth).
    dem_only = ~seen_cell[cells] & np.isfinite(dem_up[cells])
    sk[dem_only] = np.hypot(sk[dem_only], zk[dem_only] - dem_up[cells][dem_only])
    ok = np.isfinite(zk) & np.isfinite(sk)
    z = np.full(e_all.shape, NODATA)
    sigma = np.full(e_all.shape, NODATA)
    z[cells[ok]], sigma[cells[ok]] = zk[ok], sk[ok]
    mask2 = (z != NODATA).reshape(ee.shape)
    z, sigma = z.reshape(ee.shape), sigma.reshape(ee.shape)
    if box_m is None and mask2.any():  # crop to the cells with data
        rr, cc = np.nonzero(mask2.any(axis=1))[0], np.nonzero(mask2.any(axis=0))[0]
        rsl, csl = slice(rr[0], rr[-1] + 1), slice(cc[0], cc[-1] + 1)
        rows, cols, east, north = rows[rsl], cols[csl], east[csl], north[rsl]
        mask2, z, sigma = mask2[rsl, csl], z[rsl, csl], sigma[rsl, csl]
    bands = np.stack([z, sigma])
    crs = _store_crs(store) if direct else _dive_crs(run)
    profile = dict(
        driver="GTiff",
        height=len(rows),
        width=len(cols),
        count=2,
        dtype="float64",
        transform=from_origin(float(east[0] - res / 2), float(north[0] + res / 2), res, res),
        nodata=NODATA,
    )
    if crs:
        profile["crs"] = crs
    # Encoded in memory and written by Python: a full disk is then one OSError ("File too
    # large", "No space left on device"), not libtiff's lines on stderr and a vague GDAL error.
    with MemoryFile() as mem:
        with mem.open(**profile) as dst:
            dst.write(bands)
            dst.set_band_description(1, "elevation_m")
            dst.set_band_description(2, "sigma_m")
        try:
            with atomic_path(out, suffix=out.suffix) as tmp, open(tmp, "wb") as f:
                f.write(mem.getbuffer())
        except OSError as exc:
            if exc.errno is None or exc.filename is not None:
                raise
            raise OSError(exc.errno, exc.strerror, str(out)) from exc  # name the file
    return (
        f"{out}: {len(cols)} x {len(rows)} cells at {res:g} m, {int(mask2.sum())} with data, "
        f"CRS {crs or 'none (the dive has none)'}"
    )


def _bias_cov(snap: dict[str, Any]) -> F64:
    """Cov(B) (3, 3), m^2, of the stored window."""
    cov = np.asarray(snap["covariance"], dtype=float)
    n = int(np.asarray(snap["state"]).shape[0])
    return cov.reshape(n, n)[-3:, -3:]


def _sigma_bound(
    fi: F64,
    fj: F64,
    slope: F64,
    var: F64,
    gain: F64,
    bias_cov: F64,
    origin: tuple[int, int],
) -> F64:
    """Upper bound (n,), m, on the one-sigma of the height at a fixed (east, north) of the
    cells at lattice coordinates ``fi``, ``fj`` (n,) with slopes ``slope`` (n, 2) (dz/de,
    dz/dn): sum_k w_k sqrt(var_z + s_e^2 var_e + s_n^2 var_n) over the 16 control points
    (``var`` (nj, ni, 3), m^2, given B, control point (i, j) at [j - origin[1], i - origin[0]])
    plus the sd of the bias's part, sqrt(g Cov(B) g^T) with g the weighted gains ``gain``
    (nj, ni, 3, 3) and ``bias_cov`` (3, 3), m^2. NaN where a control point is missing."""
    se, sn = slope[:, 0], slope[:, 1]
    si, wi = _bspline_weights(fi)
    sj, wj = _bspline_weights(fj)
    i0, j0 = origin
    n = fi.shape[0]
    bound = np.zeros(n)
    # z = B_z + sum w (P_z + ...) - slope . (B_e, B_n) at a fixed (east, north).
    g = np.column_stack([-se, -sn, np.ones(n)])
    ok = np.ones(n, dtype=bool)
    for b in range(4):
        for a in range(4):
            jj, ii = sj + b - j0, si + a - i0
            inside = (jj >= 0) & (jj < var.shape[0]) & (ii >= 0) & (ii < var.shape[1])
            jc, ic = np.clip(jj, 0, var.shape[0] - 1), np.clip(ii, 0, var.shape[1] - 1)
            v = var[jc, ic]
            ok &= inside & np.isfinite(v).all(axis=-1)
            w = wi[:, a] * wj[:, b]
            s2 = v[:, 2] + se**2 * v[:, 0] + sn**2 * v[:, 1]
            bound += w * np.sqrt(np.maximum(np.nan_to_num(s2, nan=0.0), 0.0))
            gk = gain[jc, ic]
            g += w[:, None] * (gk[:, 2, :] - se[:, None] * gk[:, 0, :] - sn[:, None] * gk[:, 1, :])
    bias_var = np.einsum("ne,ef,nf->n", g, bias_cov, g)
    out: F64 = bound + np.sqrt(np.maximum(bias_var, 0.0))
    out[~ok] = np.nan
    return out
