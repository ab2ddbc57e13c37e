"""Export an unbounded map (a result's ``map.zarr``) as a GeoTIFF that GIS tools read: band 1
elevation (up, m), band 2 its one-sigma (m), NODATA (-9999) where the map has neither seen
the terrain nor had a DEM prior, in the dive's CRS (none for a simulated dive without one).
"Seen" means the nearest control point came from the DEM, or was estimated with a sigma at
least 10% below the prior's ``sigma_z_m`` (it was in the window and the beams reached it).
Cells are centred on a grid of ``resolution_m`` aligned to the map's lattice origin, so the
lattice's control points (tile corners included) fall on cell centres."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from seaspline.errors import MapStoreError, SettingsError
from seaspline.io.atomic import atomic_path
from seaspline.io.map_store import load_map, read_map_snapshot

NODATA = -9999.0


def _dive_crs(result: Path) -> str | None:
    """The CRS of the dive a result was made from (run.json names the dive), if it has one."""
    try:
        run = json.loads((result / "run.json").read_text())
        dive = json.loads((Path(run["dive"]) / "dive.json").read_text())
    except (OSError, KeyError, ValueError):
        return None
    crs = dive.get("crs")
    return None if crs is None else str(crs)


def _store_crs(store: Path) -> str | None:
    """The CRS a merged map store names (attribute ``crs``), if any."""
    import zarr

    crs = zarr.open_group(str(store), mode="r").attrs.get("crs")
    return None if crs is None else str(crs)


def export_geotiff(
    result: Path,
    out: Path,
    resolution_m: float | None = None,
    box_m: tuple[float, float, float, float] | None = None,
) -> str:
    """Write ``out`` (GeoTIFF) from ``result``/map.zarr (or the map store ``result``); returns a
    one-line summary.

    Parameters
    ----------
    resolution_m
        Cell size, m (default the map's spacing / 4).
    box_m
        (east0, north0, east1, north1), m, in the map's frame (the dive's CRS): only the cells
        whose centres fall inside; default every tile's extent. The map grows tiles from the
        DEM wherever its window passed, so a short dive's map spans far more than its track.
    """
    from rasterio.io import MemoryFile
    from rasterio.transform import from_origin

    # A result folder, or a map store itself (e.g. one written by `seaspline batch merge-maps`).
    direct = (result / "zarr.json").is_file() and (result / "tiles").is_dir()
    store = result if direct else result / "map.zarr"
    if not store.exists():
        raise MapStoreError(
            f"{result}: no map.zarr (was it run with --dense? export needs the unbounded map)"
        )
    snap = read_map_snapshot(store)
    m = load_map(store)
    h = m.spacing_m
    res = resolution_m if resolution_m is not None else h / 4.0
    if not (np.isfinite(res) and res > 0):
        raise MapStoreError(f"--resolution-m must be positive, got {res}")
    keys = np.asarray(snap["tile_keys"], dtype=np.int64).reshape(-1, 2)
    source = np.asarray(snap["tile_source"])
    if len(keys) == 0:
        raise MapStoreError(f"{store}: the map has no tiles")
    t = source.shape[-1]
    # Lattice indices of every stored control point, and whether each came from the DEM.
    all_i, all_j, dem_pt = [], [], []
    for (ti, tj), src in zip(keys, source, strict=True):
        b, a = np.nonzero(np.ones_like(src, dtype=bool))
        all_i.append(ti * t + a)
        all_j.append(tj * t + b)
        dem_pt.append(src[b, a] == 1)
    ii, jj, from_dem = np.concatenate(all_i), np.concatenate(all_j), np.concatenate(dem_pt)
    o_e, o_n = m.origin_en
    step = h / res
    # Grid cells (centres) over the tiles' extent less the outermost spacing, aligned to the origin.
    c0 = int(np.ceil((ii.min() + 1) * step))
    c1 = int(np.floor((ii.max() - 1) * step))
    r0 = int(np.ceil((jj.min() + 1) * step))
    r1 = int(np.floor((jj.max() - 1) * step))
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
    cols = np.arange(c0, c1 + 1)
    rows = np.arange(r1, r0 - 1, -1)  # north-up: first row northernmost
    east = o_e + cols * res
    north = o_n + rows * res
    ee, nn = np.meshgrid(east, north)
    z, sigma = m.height(ee.ravel(), nn.ravel())
    dem = np.zeros((int(jj.max() - jj.min()) + 1, int(ii.max() - ii.min()) + 1), dtype=bool)
    dem[jj - jj.min(), ii - ii.min()] = from_dem
    ci = np.clip(np.rint((ee.ravel() - o_e) / h).astype(np.int64) - ii.min(), 0, dem.shape[1] - 1)
    cj = np.clip(np.rint((nn.ravel() - o_n) / h).astype(np.int64) - jj.min(), 0, dem.shape[0] - 1)
    sigma_z = float(snap["config"]["sigma_z_m"])
    mask = (dem[cj, ci] | (sigma < 0.9 * sigma_z)) & np.isfinite(z) & np.isfinite(sigma)
    bands = np.stack([np.where(mask, z, NODATA), np.where(mask, sigma, NODATA)]).reshape(
        2, len(rows), len(cols)
    )
    crs = _store_crs(store) if direct else _dive_crs(result)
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
            with atomic_path(out, suffix=out.suffix or ".tif") as tmp, open(tmp, "wb") as f:
                f.write(mem.getbuffer())
        except OSError as exc:
            if exc.errno is None or exc.filename is not None:
                raise
            raise OSError(exc.errno, exc.strerror, str(out)) from exc  # name the file
    return (
        f"{out}: {len(cols)} x {len(rows)} cells at {res:g} m, {int(mask.sum())} with data, "
        f"CRS {crs or 'none (the dive has none)'}"
    )
