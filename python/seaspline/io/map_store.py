"""The unbounded map on disk: a Zarr v3 group (``map.zarr``), format ``seaspline-map-store/1``.

Layout (docs/formats.md "Map store"): group attributes hold the lattice (``spacing_m``,
``origin_en``), ``window_cp``, ``window_origin``, the fallback plane, the filter ``config``
and the counters and ``relief_var_m2`` (the adaptive relief variance, m^2); ``window/`` holds
the active window exactly (``state`` (N,), ``covariance`` (N, N), ``build_ctrl`` (W^2, 3),
``beam_uv`` (k, 2), ``floor`` (N,), ``command`` (3,): warm start u, v and held heading in
radians, NaN for none; ``last_position`` (3,), m, NaN before the first update); ``tiles/``
holds every tile, one Zarr chunk per tile: ``keys`` (T, 2) int64 tile indices; ``mean`` (T,
32, 32, 3), metres, and ``gain`` (T, 32, 32, 3, 3), so that P = mean + gain B for the bias B
(rows north); ``var`` (T, 32, 32, 3), m^2, the variance given B; ``source`` (T, 32, 32) uint8
(0 fallback plane, 1 prior, 2 estimated). The window's points are written to their tiles
before saving, so ``tiles/`` alone is the whole map (readable by xarray or Dask). Saving is
atomic.
"""

from __future__ import annotations

import asyncio
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any

import numpy as np
import zarr
from numpy.typing import ArrayLike, NDArray

from seaspline._core import SplineTerrainMap
from seaspline.errors import MapStoreError, SeasplineError
from seaspline.io.atomic import atomic_dir

FORMAT = "seaspline-map-store/1"
Prior = Callable[[NDArray[np.float64], NDArray[np.float64]], ArrayLike]

_ATTRS = (
    "spacing_m",
    "window_cp",
    "rejected_run",
    "config",
    "stats",
    "map_stats",
    "relief_var_m2",
    "noise_scale",
)
_LISTS = ("origin_en", "window_origin", "plane_point", "plane_normal")


#: How long a failed read or write waits for the chunk tasks it left running, s.
SETTLE_TIMEOUT_S = 30.0


async def _wait_for_other_tasks(timeout_s: float) -> None:
    me = asyncio.current_task()
    deadline = asyncio.get_running_loop().time() + timeout_s
    while others := [t for t in asyncio.all_tasks() if t is not me and not t.done()]:
        left_s = deadline - asyncio.get_running_loop().time()
        if left_s <= 0:
            return
        await asyncio.wait(others, timeout=left_s)


@contextmanager
def _settled_on_error() -> Iterator[None]:
    """Zarr I/O that, when it raises, first lets the chunk tasks it started finish.

    Zarr reads and writes an array's chunks as concurrent tasks on its own event loop; when
    one chunk fails the call raises at once and the others run on. A process that then exits
    (the command line's one-line error) would destroy them pending, and asyncio prints "Task
    was destroyed but it is pending!" for each; a failed save would also go on writing into
    the folder being removed."""
    try:
        yield
    except BaseException:
        from zarr.core.sync import sync

        with suppress(RuntimeError):  # zarr's loop is already closed (interpreter exit)
            sync(_wait_for_other_tasks(SETTLE_TIMEOUT_S))
        raise


def save_map(m: SplineTerrainMap, path: str | os.PathLike[str]) -> Path:
    """Write ``m`` (window flushed into its tiles first) to the Zarr folder ``path``, atomically."""
    m.flush()
    snap = m.snapshot()
    target = Path(path)
    with atomic_dir(target) as tmp, _settled_on_error():
        root = zarr.open_group(str(tmp), mode="w", zarr_format=3)
        root.attrs["format"] = FORMAT
        for key in _ATTRS:
            root.attrs[key] = snap[key]
        for key in _LISTS:
            root.attrs[key] = np.asarray(snap[key]).tolist()
        window = root.create_group("window")
        command = np.array([*snap["command_uv"], snap["command_heading_rad"]], dtype=float)
        for key, value in (
            ("state", snap["state"]),
            ("covariance", snap["covariance"]),
            ("build_ctrl", snap["build_ctrl"]),
            ("beam_uv", snap["beam_uv"]),
            ("floor", snap["floor"]),
            ("command", command),
            ("last_position", np.asarray(snap["last_position"], dtype=float)),
        ):
            window.create_array(key, data=np.ascontiguousarray(value))
        tiles = root.create_group("tiles")
        n_tiles = len(snap["tile_keys"])
        tiles.create_array("keys", data=np.asarray(snap["tile_keys"], dtype=np.int64).reshape(n_tiles, 2))
        for key in ("mean", "gain", "var", "source"):
            data = np.asarray(snap[f"tile_{key}"])
            tiles.create_array(key, data=data, chunks=(1, *data.shape[1:]) if n_tiles else "auto")
    return target


def _array(group: Any, key: str) -> NDArray[Any]:
    """The Zarr array ``key`` of ``group`` read whole (a KeyError when it is missing)."""
    a = group[key]
    if not isinstance(a, zarr.Array):
        raise KeyError(f"{key} is not an array")
    return np.asarray(a[...])


def read_map_snapshot(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The ``snapshot()`` dict of the map stored at ``path`` (e.g. to seed a new dive's map:
    ``SplineTerrainMap(..., seed=read_map_snapshot(path))``)."""
    return _read(Path(path))


def _read(path: Path) -> dict[str, Any]:
    with _settled_on_error():
        return _read_store(path)


def _read_store(path: Path) -> dict[str, Any]:
    try:
        root = zarr.open_group(str(path), mode="r")
    except (FileNotFoundError, ValueError, KeyError, zarr.errors.GroupNotFoundError) as exc:
        raise MapStoreError(f"{path}: not a seaspline map store ({exc})") from exc
    fmt = root.attrs.get("format")
    if fmt != FORMAT:
        raise MapStoreError(f"{path}: unknown format {fmt!r}; this version reads {FORMAT!r}")
    try:
        # relief_var_m2, noise_scale and window/last_position (the adaptive noise) are optional:
        # stores written before them restore with the configured relief sigma and scale 1.
        snap: dict[str, Any] = {key: root.attrs[key] for key in _ATTRS if key in root.attrs}
        for key in _LISTS:
            snap[key] = np.asarray(root.attrs[key])
        snap["origin_en"] = snap["origin_en"].astype(float)
        snap["window_origin"] = snap["window_origin"].astype(np.int64)
        w, t = root["window"], root["tiles"]
        for key in ("state", "covariance", "build_ctrl", "beam_uv", "floor"):
            snap[key] = _array(w, key)
        if "last_position" in w:  # type: ignore[operator]
            snap["last_position"] = _array(w, "last_position").astype(float)
        command = _array(w, "command").astype(float)
        snap["command_uv"], snap["command_heading_rad"] = command[:2], float(command[2])
        snap["tile_keys"] = _array(t, "keys").astype(np.int64)
        for key in ("mean", "gain", "var", "source"):
            snap[f"tile_{key}"] = _array(t, key)
        snap["tile_source"] = snap["tile_source"].astype(np.uint8)
    except (KeyError, ValueError, TypeError) as exc:
        raise MapStoreError(f"{path}: incomplete map store ({exc})") from exc
    except RuntimeError as exc:  # a damaged chunk (the codec's "Zstd decompression error")
        raise MapStoreError(f"{path}: damaged map store ({exc})") from exc
    return snap


def load_map(path: str | os.PathLike[str], prior: Prior | None = None) -> SplineTerrainMap:
    """Read a map written by :func:`save_map`; it continues exactly where it was saved.
    ``prior`` (as for ``SplineTerrainMap``) serves tiles created from now on."""
    p = Path(path)
    return map_from_snapshot(_read(p), p, prior)


def map_from_snapshot(snap: dict[str, Any], path: Path, prior: Prior | None = None) -> SplineTerrainMap:
    """The map of a snapshot read from the store at ``path`` (the core checks its values; a
    bad one is a :class:`MapStoreError` naming ``path``)."""
    p = path
    try:
        return SplineTerrainMap.from_snapshot(snap, prior)
    except SeasplineError as exc:  # the core's check of the values (no file name)
        raise MapStoreError(f"{p}: invalid map store ({exc})") from exc
    except (KeyError, TypeError, ValueError) as exc:  # a missing or wrong-typed attribute
        raise MapStoreError(f"{p}: invalid map store ({type(exc).__name__}: {exc})") from exc
