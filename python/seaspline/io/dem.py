"""A-priori DEMs: read any GDAL raster (GeoTIFF, ESRI ASCII grid, NetCDF/GMT grids GDAL
reads) through rasterio, write GeoTIFF and ESRI ASCII. Elevation is up in metres; nodata
becomes NaN; depth-positive grids are converted on request and flagged; geographic grids
can be reprojected to their UTM zone (pyproj)."""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from seaspline._core import HeightGrid
from seaspline.errors import DemError
from seaspline.io.atomic import atomic_path

F64 = NDArray[np.float64]


@dataclass
class Dem:
    """A regular elevation grid: ``up_m[j, i]`` at (``east_m[i]``, ``north_m[j]``), pixel centres."""

    east_m: F64
    north_m: F64
    up_m: F64
    crs: str | None = None
    #: The file held depths (positive down) that were negated to elevations.
    converted_from_depth: bool = False

    @property
    def resolution_m(self) -> float:
        return float(abs(self.east_m[1] - self.east_m[0]))

    @property
    def extent_m(self) -> tuple[float, float, float, float]:
        """(e0, n0, e1, n1) of the pixel centres."""
        return (
            float(self.east_m.min()),
            float(self.north_m.min()),
            float(self.east_m.max()),
            float(self.north_m.max()),
        )


def height_grid(dem: Dem) -> HeightGrid:
    """The DEM as a bilinear :class:`~seaspline._core.HeightGrid` (north axis made increasing;
    NaN off the grid and beside a hole)."""
    north, up = dem.north_m, dem.up_m
    if north[0] > north[-1]:  # raster order: north first
        north, up = north[::-1], up[::-1]
    return HeightGrid(dem.east_m, north, up)


#: The largest elevation magnitude a DEM cell may hold, m (the deepest trench is 11 km).
MAX_ABS_ELEVATION_M = 1.0e5


def utm_crs_for(lon_deg: float, lat_deg: float) -> str:
    """EPSG code of the UTM zone containing (lon, lat)."""
    zone = int((lon_deg + 180.0) // 6.0) % 60 + 1
    return f"EPSG:{(32600 if lat_deg >= 0 else 32700) + zone}"


def read_dem(path: str | os.PathLike[str], depth_positive: bool = False, to_utm: bool = False) -> Dem:
    """Read a DEM. ``depth_positive`` negates values (depths) to elevations; ``to_utm``
    reprojects a geographic grid to its UTM zone (bilinear)."""

    p = Path(path)
    if not p.exists():
        raise DemError(f"{p}: no such file")
    # Warnings (e.g. NotGeoreferencedWarning) are held back: a file that then fails gives one
    # error line; one that reads gives its warnings.
    with warnings.catch_warnings(record=True) as held:
        warnings.simplefilter("always")
        dem = _read_dem(p, depth_positive, to_utm)
    for w in held:
        warnings.warn(w.message, w.category, stacklevel=2)
    return dem


def _read_dem(p: Path, depth_positive: bool, to_utm: bool) -> Dem:
    import rasterio
    from rasterio.errors import RasterioIOError
    from rasterio.warp import Resampling, calculate_default_transform, reproject

    try:
        with rasterio.open(p) as src:
            band = src.read(1, masked=True).astype(float)
            z = np.ma.filled(band, np.nan)
            transform, crs = src.transform, src.crs
            if to_utm and crs is not None and crs.is_geographic:
                cx = transform.c + transform.a * src.width / 2
                cy = transform.f + transform.e * src.height / 2
                dst_crs = utm_crs_for(cx, cy)
                dst_t, w, h = calculate_default_transform(crs, dst_crs, src.width, src.height, *src.bounds)
                out = np.full((h, w), np.nan)
                reproject(
                    z,
                    out,
                    src_transform=transform,
                    src_crs=crs,
                    dst_transform=dst_t,
                    dst_crs=dst_crs,
                    resampling=Resampling.bilinear,
                    src_nodata=np.nan,
                    dst_nodata=np.nan,
                )
                z, transform, crs = out, dst_t, rasterio.crs.CRS.from_string(dst_crs)
    except RasterioIOError as exc:
        raise DemError(f"{p}: cannot read raster ({exc})") from None
    if transform.b != 0 or transform.d != 0:
        raise DemError(f"{p}: rotated rasters are not supported")
    ny, nx = z.shape
    if nx < 2 or ny < 2:
        raise DemError(f"{p}: a DEM needs at least 2 x 2 cells, got {nx} x {ny}")
    east = transform.c + transform.a * (np.arange(nx) + 0.5)
    north = transform.f + transform.e * (np.arange(ny) + 0.5)
    if depth_positive:
        z = -z
    if not np.isfinite(z).any():
        raise DemError(f"{p}: every cell is nodata")
    _check_plausible(p, z)
    return Dem(east, north, z, None if crs is None else crs.to_string(), depth_positive)


def _check_plausible(p: Path, z: F64) -> None:
    """A :class:`DemError` naming the first cell (row, column) whose value is infinite or
    beyond :data:`MAX_ABS_ELEVATION_M` (an undeclared nodata or a damaged file)."""
    with np.errstate(invalid="ignore"):
        bad = np.argwhere(np.isinf(z) | (np.abs(z) > MAX_ABS_ELEVATION_M))
    if len(bad):
        row, col = (int(v) for v in bad[0])
        raise DemError(
            f"{p}: row {row} column {col}: elevation {float(z[row, col])!r} m is not plausible "
            f"(|z| > {MAX_ABS_ELEVATION_M:g} m; {len(bad)} such cells)"
        )


def read_dem_window(
    path: str | os.PathLike[str], box_m: tuple[float, float, float, float], depth_positive: bool = False
) -> Dem | None:
    """The cells of a projected DEM within ``box_m`` (east0, north0, east1, north1), metres,
    read with a windowed raster read (the file is never loaded whole), plus one cell around;
    None when the box misses the raster or holds no valid cell."""
    import rasterio
    from rasterio.errors import RasterioIOError
    from rasterio.windows import Window, from_bounds

    p = Path(path)
    if not p.exists():
        raise DemError(f"{p}: no such file")
    e0, n0, e1, n1 = box_m
    try:
        with rasterio.open(p) as src:
            if src.crs is not None and src.crs.is_geographic:
                raise DemError(f"{p}: a geographic (lon/lat) DEM; reproject it to a projected CRS first")
            t = src.transform
            if t.b != 0 or t.d != 0:
                raise DemError(f"{p}: rotated rasters are not supported")
            win = from_bounds(e0, n0, e1, n1, t).round_offsets(op="floor").round_lengths(op="ceil")
            col0, row0 = max(int(win.col_off) - 1, 0), max(int(win.row_off) - 1, 0)
            col1 = min(int(win.col_off + win.width) + 1, src.width)
            row1 = min(int(win.row_off + win.height) + 1, src.height)
            if col1 - col0 < 2 or row1 - row0 < 2:
                return None
            window = Window(col0, row0, col1 - col0, row1 - row0)
            band = src.read(1, window=window, masked=True).astype(float)
            z = np.ma.filled(band, np.nan)
            crs = src.crs
    except RasterioIOError as exc:
        raise DemError(f"{p}: cannot read raster ({exc})") from None
    east = t.c + t.a * (np.arange(col0, col1) + 0.5)
    north = t.f + t.e * (np.arange(row0, row1) + 0.5)
    if depth_positive:
        z = -z
    if not np.isfinite(z).any():
        return None
    _check_plausible(p, z)
    return Dem(east, north, z, None if crs is None else crs.to_string(), depth_positive)


def _transform(dem: Dem) -> object:
    from rasterio.transform import from_origin

    res_e = float(dem.east_m[1] - dem.east_m[0])
    res_n = float(dem.north_m[1] - dem.north_m[0])
    if not np.allclose(np.diff(dem.east_m), res_e) or not np.allclose(np.diff(dem.north_m), res_n):
        raise DemError("DEM axes must be regularly spaced to write a raster")
    # Rasters are stored north-up: first row is the northernmost.
    west = float(dem.east_m.min()) - abs(res_e) / 2
    north = float(dem.north_m.max()) + abs(res_n) / 2
    return from_origin(west, north, abs(res_e), abs(res_n))


def _north_up(dem: Dem) -> F64:
    z = dem.up_m
    if dem.east_m[1] < dem.east_m[0]:
        z = z[:, ::-1]
    if dem.north_m[1] > dem.north_m[0]:
        z = z[::-1, :]
    return np.ascontiguousarray(z)


def write_dem(dem: Dem, path: str | os.PathLike[str]) -> None:
    """Write ``dem`` atomically as GeoTIFF (``.tif``) or ESRI ASCII grid (``.asc``)."""
    import rasterio

    p = Path(path)
    driver = {".tif": "GTiff", ".tiff": "GTiff", ".asc": "AAIGrid"}.get(p.suffix.lower())
    if driver is None:
        raise DemError(f"{p}: unknown DEM extension (use .tif or .asc)")
    z = _north_up(dem)
    nodata = -9999.0
    data = np.where(np.isfinite(z), z, nodata)
    profile = dict(
        driver=driver,
        height=z.shape[0],
        width=z.shape[1],
        count=1,
        dtype="float64",
        transform=_transform(dem),
        nodata=nodata,
    )
    if dem.crs:
        profile["crs"] = dem.crs
    with atomic_path(p, suffix=p.suffix) as tmp:
        with rasterio.open(tmp, "w", **profile) as dst:
            dst.write(data, 1)
        if driver == "AAIGrid":
            # GDAL writes the CRS beside the grid (.prj); keep it with the final name.
            prj = tmp.with_suffix(".prj")
            if prj.exists():
                os.replace(prj, p.with_suffix(".prj"))
            aux = Path(str(tmp) + ".aux.xml")
            if aux.exists():
                aux.unlink()
