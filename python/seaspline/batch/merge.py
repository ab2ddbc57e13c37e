"""``batch merge-maps``: the maps of every result at a site fused into one map store, per
control point, by information (inverse-variance) weighting.

Each result's ``map.zarr`` stores a control point as P = mean + G B with its variance given
the bias B (docs/formats.md "Map store"). A dive's bias-corrected map is P at its own final
B with the variance B adds, var + G Cov(B) G^T per coordinate (the rule a later dive's
``--map`` seed uses, ``seed_from`` in the core), in the map frame where dives agree. The merge
puts every dive on the first dive's lattice (same spacing; origins a whole number of spacings
apart), and per control point and coordinate takes the inverse-variance mean
sum(P_k / var_k) / sum(1 / var_k) with variance 1 / sum(1 / var_k) over the dives that store
the point. It is computed with dask arrays, one output tile (32 x 32 points) per chunk, from
the stores' own per-tile chunks. Treating the dives as independent counts the a-priori DEM
they share once per dive (docs/decisions/35-merging-site-maps.md).

The output is a map store (``seaspline-map-store/1``) with bias 0 and no gains, its window
rebuilt from the merged tiles, that ``seaspline export-map`` and ``seaspline run --map`` read."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import zarr
from numpy.typing import NDArray

from seaspline.batch.summary import complete_results
from seaspline.batch.tasks import read_task
from seaspline.errors import BatchError
from seaspline.io.atomic import atomic_dir
from seaspline.io.map_store import FORMAT, read_map_snapshot

F64 = NDArray[np.float64]
TILE = 32


class MapSource(NamedTuple):
    """One result's map: its result folder and dive, the store, the lattice ``spacing_m`` and
    ``origin_en`` (m), its ``shift_ij`` onto the merged lattice (control points), the final bias
    ``bias_m`` (3,) and its covariance ``cov_bias_m2`` (3, 3), and its tile ``keys`` (T, 2)."""

    result: Path
    dive: str
    store: Path
    spacing_m: float
    origin_en: tuple[float, float]
    shift_ij: tuple[int, int]
    bias_m: F64
    cov_bias_m2: F64
    keys: NDArray[np.int64]


class MergeSummary(NamedTuple):
    """What the merge wrote: the store, the dives fused, tiles and control points written and
    how many points more than one dive stored."""

    out: Path
    dives: list[str]
    tiles: int
    points: int
    shared_points: int

    def line(self) -> str:
        """One line for the command line."""
        return (
            f"{self.out}: {len(self.dives)} dives fused, {self.tiles} tiles, {self.points} control points "
            f"({self.shared_points} stored by two or more dives)"
        )


def _matches(settings: list[str], where: list[str]) -> bool:
    have = {}
    for item in settings:
        name, _, value = item.partition("=")
        have[name] = value
    for item in where:
        name, sep, value = item.partition("=")
        if not sep or name not in have:
            return False
        try:
            if float(have[name]) != float(value):
                return False
        except ValueError:
            if have[name] != value:
                return False
    return True


def select_results(results: Path, site: str, where: list[str]) -> list[Path]:
    """The complete results at ``site`` whose settings include every ``NAME=VALUE`` of
    ``where``, with a ``map.zarr``; each dive may appear once (a dive fused with itself would
    count its information twice). Raises :class:`~seaspline.errors.BatchError` otherwise."""
    chosen: dict[str, list[Path]] = {}
    for res in complete_results(results):
        task = read_task(res)
        if task["site"] == site and _matches(list(task["settings"]), where) and (res / "map.zarr").is_dir():
            chosen.setdefault(str(task["dive"]), []).append(res)
    if not chosen:
        raise BatchError(f"{results}: no complete results with a map.zarr at site {site!r} matching {where}")
    twice = {d: r for d, r in chosen.items() if len(r) > 1}
    if twice:
        d, r = next(iter(twice.items()))
        raise BatchError(
            f"dive {d} has {len(r)} results ({', '.join(p.name for p in r)}): choose one settings "
            "combination with --where NAME=VALUE"
        )
    return [r[0] for _, r in sorted(chosen.items())]


def map_source(
    result: Path, dive: str, origin_en: tuple[float, float] | None, spacing_m: float | None
) -> MapSource:
    """Read a result's map metadata (not its tiles) and place it on the merged lattice (the
    given ``origin_en`` and ``spacing_m``, or its own for the first)."""
    store = result / "map.zarr"
    root = zarr.open_group(str(store), mode="r")
    if root.attrs.get("format") != FORMAT:
        raise BatchError(f"{store}: not a {FORMAT} map store")
    attrs: dict[str, Any] = dict(root.attrs)
    h = float(attrs["spacing_m"])
    o = [float(v) for v in attrs["origin_en"]]
    origin = origin_en or (o[0], o[1])
    spacing = spacing_m or h
    if abs(h - spacing) > 1e-9 * spacing:
        raise BatchError(
            f"{store}: control-point spacing {h} m differs from the merge's {spacing} m "
            "(maps merge on one lattice: run the batch with a fixed --cp-per-km)"
        )
    si, sj = (o[0] - origin[0]) / spacing, (o[1] - origin[1]) / spacing
    if abs(si - round(si)) > 1e-6 or abs(sj - round(sj)) > 1e-6:
        raise BatchError(f"{store}: lattice origin {o} is not on the merge's lattice (origin {list(origin)})")
    state = np.asarray(root["window/state"][...], dtype=float)  # type: ignore[index]
    cov = root["window/covariance"]
    n = state.shape[0]
    cov_bb = np.asarray(cov[n - 3 : n, n - 3 : n], dtype=float)  # type: ignore[index]
    keys = np.asarray(root["tiles/keys"][...], dtype=np.int64).reshape(-1, 2)  # type: ignore[index]
    return MapSource(result, dive, store, h, (o[0], o[1]), (round(si), round(sj)), state[-3:], cov_bb, keys)


def corrected_tiles(src: MapSource) -> tuple[Any, Any, Any]:
    """Dask arrays of one store's bias-corrected tiles, one chunk per tile: P = mean + G B (T,
    32, 32, 3), m; its variance var + G Cov(B) G^T (T, 32, 32, 3), m^2; and ``source`` (T, 32, 32)."""
    import dask.array as da

    path = str(src.store)
    mean = da.from_zarr(path, component="tiles/mean")
    gain = da.from_zarr(path, component="tiles/gain")
    var = da.from_zarr(path, component="tiles/var")
    source = da.from_zarr(path, component="tiles/source")
    p = mean + (gain * src.bias_m).sum(axis=-1)
    v = var + ((gain @ src.cov_bias_m2) * gain).sum(axis=-1)
    return p, v, source


def _fuse_tile(
    parts: list[tuple[F64, F64, NDArray[np.uint8], tuple[slice, slice], tuple[slice, slice]]],
    fill_mean: F64,
    fill_var: F64,
) -> tuple[F64, F64, NDArray[np.uint8]]:
    """One output tile from its contributions (each a source tile's P (1, 32, 32, 3), variance,
    source, and the source and destination (row, column) slices): the inverse-variance mean
    and variance per point and coordinate, the highest source; ``fill_*`` where none."""
    info = np.zeros((TILE, TILE, 3))
    info_p = np.zeros((TILE, TILE, 3))
    source = np.zeros((TILE, TILE), dtype=np.uint8)
    for p, v, s, (sr, sc), (dr, dc) in parts:
        pp, vv = p[0][sr, sc], v[0][sr, sc]
        ok = np.isfinite(pp) & np.isfinite(vv) & (vv > 0)
        w = np.where(ok, 1.0 / np.where(ok, vv, 1.0), 0.0)
        info[dr, dc] += w
        info_p[dr, dc] += w * np.where(ok, pp, 0.0)
        source[dr, dc] = np.maximum(source[dr, dc], np.where(ok.all(axis=-1), s[0][sr, sc], 0))
    seen = info > 0
    mean = np.where(seen, info_p / np.where(seen, info, 1.0), fill_mean)
    var = np.where(seen, 1.0 / np.where(seen, info, 1.0), fill_var)
    return mean, var, source


def _overlaps(
    key: NDArray[np.int64], shift: tuple[int, int]
) -> list[tuple[tuple[int, int], tuple[slice, slice], tuple[slice, slice]]]:
    """Where source tile ``key`` (a, b), shifted by ``shift`` control points, lands: output
    tile keys with the source and destination (row, column) slices."""
    i0, j0 = int(key[0]) * TILE + shift[0], int(key[1]) * TILE + shift[1]
    out = []
    for A in range(math.floor(i0 / TILE), math.floor((i0 + TILE - 1) / TILE) + 1):
        for B in range(math.floor(j0 / TILE), math.floor((j0 + TILE - 1) / TILE) + 1):
            c0, c1 = max(i0, A * TILE), min(i0 + TILE, (A + 1) * TILE)
            r0, r1 = max(j0, B * TILE), min(j0 + TILE, (B + 1) * TILE)
            out.append(
                (
                    (A, B),
                    (slice(r0 - j0, r1 - j0), slice(c0 - i0, c1 - i0)),
                    (slice(r0 - B * TILE, r1 - B * TILE), slice(c0 - A * TILE, c1 - A * TILE)),
                )
            )
    return out


def _fill(
    snap: dict[str, Any], keys: NDArray[np.int64], origin: tuple[float, float], h: float
) -> tuple[F64, F64]:
    """Points no dive stored: the first map's fallback plane, with its prior variances
    (sigma_xy^2, sigma_xy^2, sigma_z^2), shaped (T, 32, 32, 3)."""
    pt, nrm = np.asarray(snap["plane_point"], dtype=float), np.asarray(snap["plane_normal"], dtype=float)
    cfg = snap["config"]
    jj, ii = np.mgrid[0:TILE, 0:TILE]
    e = origin[0] + h * (keys[:, 0, None, None] * TILE + ii[None])
    n = origin[1] + h * (keys[:, 1, None, None] * TILE + jj[None])
    z = pt[2] - (nrm[0] * (e - pt[0]) + nrm[1] * (n - pt[1])) / nrm[2]
    mean = np.stack([e, n, z], axis=-1)
    sxy, sz = float(cfg["sigma_xy_m"]) ** 2, float(cfg["sigma_z_m"]) ** 2
    var = np.broadcast_to(np.array([sxy, sxy, sz]), mean.shape).copy()
    return mean, var


def merge_maps(sources: list[MapSource], out: Path) -> MergeSummary:
    """Fuse the maps of ``sources`` (on the first one's lattice) into the map store ``out``."""
    import dask.array as da
    from dask.delayed import delayed

    first = read_map_snapshot(sources[0].store)
    h, origin = sources[0].spacing_m, sources[0].origin_en
    contrib: dict[tuple[int, int], list[tuple[int, int, tuple[slice, slice], tuple[slice, slice]]]] = {}
    for k, src in enumerate(sources):
        for t, key in enumerate(src.keys):
            for out_key, s_sl, d_sl in _overlaps(key, src.shift_ij):
                contrib.setdefault(out_key, []).append((k, t, s_sl, d_sl))
    out_keys = np.array(sorted(contrib), dtype=np.int64).reshape(-1, 2)
    blocks = [tuple(a.to_delayed().ravel() for a in corrected_tiles(src)) for src in sources]
    fill_mean, fill_var = _fill(first, out_keys, origin, h)
    means, vars_, srcs = [], [], []
    counts = np.zeros((len(out_keys), TILE, TILE), dtype=np.int64)
    for o, key in enumerate(out_keys):
        parts = []
        for k, t, s_sl, d_sl in contrib[(int(key[0]), int(key[1]))]:
            p, v, s = blocks[k][0][t], blocks[k][1][t], blocks[k][2][t]
            parts.append((p, v, s, s_sl, d_sl))
            counts[o][d_sl] += 1
        fused = delayed(_fuse_tile, nout=3)(parts, fill_mean[o], fill_var[o])
        means.append(da.from_delayed(fused[0], (TILE, TILE, 3), dtype=float)[None])
        vars_.append(da.from_delayed(fused[1], (TILE, TILE, 3), dtype=float)[None])
        srcs.append(da.from_delayed(fused[2], (TILE, TILE), dtype=np.uint8)[None])
    mean_a, var_a, src_a = (da.concatenate(x, axis=0) for x in (means, vars_, srcs))
    n_tiles = len(out_keys)
    with atomic_dir(out) as tmp:
        root = zarr.open_group(str(tmp), mode="w", zarr_format=3)
        src_root = zarr.open_group(str(sources[0].store), mode="r")
        for key, value in src_root.attrs.items():
            root.attrs[key] = value
        root.attrs["stats"] = {k: 0 for k in first["stats"]}
        root.attrs["merged_from"] = [str(s.result) for s in sources]
        tiles = root.create_group("tiles")
        tiles.create_array("keys", data=out_keys)
        z_mean = tiles.create_array(
            "mean", shape=(n_tiles, TILE, TILE, 3), chunks=(1, TILE, TILE, 3), dtype=float
        )
        z_gain = tiles.create_array(
            "gain",
            shape=(n_tiles, TILE, TILE, 3, 3),
            chunks=(1, TILE, TILE, 3, 3),
            dtype=float,
            fill_value=0.0,
        )
        z_var = tiles.create_array(
            "var", shape=(n_tiles, TILE, TILE, 3), chunks=(1, TILE, TILE, 3), dtype=float
        )
        z_src = tiles.create_array(
            "source", shape=(n_tiles, TILE, TILE), chunks=(1, TILE, TILE), dtype=np.uint8
        )
        z_gain[...] = 0.0
        targets: list[Any] = [z_mean, z_var, z_src]
        da.store([mean_a, var_a, src_a], targets, lock=False)
        _write_window(root, first, out_keys, np.asarray(z_mean[...]), np.asarray(z_var[...]))
    return MergeSummary(
        out, [s.dive for s in sources], n_tiles, n_tiles * TILE * TILE, int((counts > 1).sum())
    )


def _write_window(root: Any, first: dict[str, Any], keys: NDArray[np.int64], mean: F64, var: F64) -> None:
    """The merged store's window: the first map's window position filled from the merged tiles
    (state [vec(Px); vec(Py); vec(Pz); B = 0], diagonal covariance of the merged variances, B
    held at 0), so the map reads the same inside and outside the window."""
    w = int(first["window_cp"])
    i0, j0 = (int(v) for v in first["window_origin"])
    index = {(int(a), int(b)): t for t, (a, b) in enumerate(keys)}
    pts = np.zeros((w * w, 3))
    pv = np.zeros((w * w, 3))
    for b in range(w):
        for a in range(w):
            i, j = i0 + a, j0 + b
            t = index[(i // TILE, j // TILE)]
            pts[a + w * b] = mean[t, j % TILE, i % TILE]
            pv[a + w * b] = var[t, j % TILE, i % TILE]
    state = np.concatenate([pts[:, 0], pts[:, 1], pts[:, 2], np.zeros(3)])
    cov = np.diag(np.concatenate([pv[:, 0], pv[:, 1], pv[:, 2], np.zeros(3)]))
    window = root.create_group("window")
    for key, value in (
        ("state", state),
        ("covariance", cov),
        ("build_ctrl", pts),
        ("beam_uv", np.asarray(first["beam_uv"], dtype=float)),
        ("floor", np.zeros(state.shape[0])),
        ("command", np.full(3, np.nan)),
        ("last_position", np.full(3, np.nan)),
    ):
        window.create_array(key, data=np.ascontiguousarray(value))


def merge_site_maps(results: Path, site: str, out: Path, where: list[str]) -> MergeSummary:
    """``batch merge-maps``: select the results (:func:`select_results`) and merge their maps."""
    chosen = select_results(results, site, where)
    first = map_source(chosen[0], str(read_task(chosen[0])["dive"]), None, None)
    sources = [first] + [
        map_source(r, str(read_task(r)["dive"]), first.origin_en, first.spacing_m) for r in chosen[1:]
    ]
    return merge_maps(sources, out)
