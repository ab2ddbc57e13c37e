"""``seaspline batch merge-maps``: two dives over overlapping ground fused per control point;
checked against an inverse-variance mean computed here from the two map stores with numpy."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import zarr
from numpy.typing import NDArray

from seaspline.batch.archive import find_dives
from seaspline.batch.merge import merge_site_maps
from seaspline.batch.tasks import TaskSpec, run_task
from seaspline.errors import BatchError
from seaspline.io.map_export import export_geotiff
from seaspline.io.map_store import load_map

F64 = NDArray[np.float64]
Points = dict[tuple[int, int], tuple[F64, F64, int]]


def corrected_points(store: Path, origin: F64 | None = None) -> tuple[Points, F64]:
    """Every stored control point of a map store by lattice index (on ``origin``'s lattice):
    (P at the final bias (3,), its variance with the bias's (3,), source)."""
    root = zarr.open_group(str(store), mode="r")
    h = float(root.attrs["spacing_m"])  # type: ignore[arg-type]
    own = np.asarray(root.attrs["origin_en"], dtype=float)
    shift = np.rint((own - (own if origin is None else origin)) / h).astype(int)
    state = np.asarray(root["window/state"][...])  # type: ignore[index]
    cov = np.asarray(root["window/covariance"][...])  # type: ignore[index]
    b, cbb = state[-3:], cov[-3:, -3:]
    keys = np.asarray(root["tiles/keys"][...])  # type: ignore[index]
    mean, gain = np.asarray(root["tiles/mean"][...]), np.asarray(root["tiles/gain"][...])  # type: ignore[index]
    var, src = np.asarray(root["tiles/var"][...]), np.asarray(root["tiles/source"][...])  # type: ignore[index]
    out: Points = {}
    for t, (a, bb) in enumerate(keys):
        for y in range(32):
            for x in range(32):
                g = gain[t, y, x]
                p = mean[t, y, x] + g @ b
                v = var[t, y, x] + np.einsum("de,ef,df->d", g, cbb, g)
                out[(32 * int(a) + x + int(shift[0]), 32 * int(bb) + y + int(shift[1]))] = (
                    p,
                    v,
                    int(src[t, y, x]),
                )
    return out, own


@pytest.fixture(scope="module")
def two_results(archive6: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("merge") / "batch"
    for dive in find_dives(archive6)[:2]:
        # Maps merge on one lattice: a fixed density (auto could choose one per dive).
        outcome = run_task(TaskSpec(dive, (), out / dive.name / "default", out, cp_per_km=100.0))
        assert outcome.status == "done", outcome.error
    return out


def test_merged_heights_are_the_inverse_variance_mean(two_results: Path, tmp_path: Path) -> None:
    merged = tmp_path / "site.zarr"
    summary = merge_site_maps(two_results, "soquel-4", merged, [])
    assert summary.dives == ["dive-1", "dive-2"]
    a, origin = corrected_points(two_results / "dive-1" / "default" / "map.zarr")
    b, _ = corrected_points(two_results / "dive-2" / "default" / "map.zarr", origin)
    m, _ = corrected_points(merged)
    both = [k for k in a if k in b and a[k][2] == 2 and b[k][2] == 2]
    assert len(both) >= 20, "the two dives should both have seen some ground"
    for k in both:
        (pa, va, _), (pb, vb, _), (pm, vm, sm) = a[k], b[k], m[k]
        expected = (pa / va + pb / vb) / (1 / va + 1 / vb)
        np.testing.assert_allclose(pm, expected, rtol=0, atol=1e-9)
        np.testing.assert_allclose(vm, 1 / (1 / va + 1 / vb), rtol=1e-12)
        assert np.sqrt(vm[2]) < min(np.sqrt(va[2]), np.sqrt(vb[2]))
        assert sm == 2
    # Points only one dive stored keep that dive's values.
    only_a = [k for k in a if k not in b]
    for k in only_a[:50]:
        np.testing.assert_allclose(m[k][0], a[k][0], atol=1e-9)
    # The merged store is a map store: it loads, its height agrees with the tiles, it exports.
    mp = load_map(merged)
    assert np.allclose(mp.bias, 0.0)
    tif = export_geotiff(merged, tmp_path / "site.tif")
    assert "with data" in tif and (tmp_path / "site.tif").is_file()


def test_merge_across_shifted_lattices(two_results: Path, tmp_path: Path) -> None:
    """A second map whose lattice origin lies 3 spacings east and 5 south (stored tiles
    renumbered by the merge): the fusion still pairs the same control points."""
    import json
    import shutil

    results = tmp_path / "batch"
    shutil.copytree(two_results / "dive-1" / "default", results / "dive-1" / "default")
    shifted = results / "dive-2" / "default"
    shutil.copytree(two_results / "dive-2" / "default", shifted)
    root = zarr.open_group(str(shifted / "map.zarr"), mode="r+")
    h = float(root.attrs["spacing_m"])  # type: ignore[arg-type]
    o = [float(v) for v in np.asarray(root.attrs["origin_en"], dtype=float)]
    root.attrs["origin_en"] = [o[0] + 3 * h, o[1] - 5 * h]
    task = json.loads((shifted / "task.json").read_text())
    assert task["dive"] == "dive-2"
    merged = tmp_path / "site.zarr"
    summary = merge_site_maps(results, "soquel-4", merged, [])
    assert summary.tiles > 4  # tiles that straddle the first lattice's tile edges
    a, origin = corrected_points(results / "dive-1" / "default" / "map.zarr")
    b, _ = corrected_points(shifted / "map.zarr", origin)
    m, _ = corrected_points(merged)
    both = [k for k in a if k in b]
    assert len(both) > 1000
    for k in both[::7]:
        (pa, va, _), (pb, vb, _) = a[k], b[k]
        np.testing.assert_allclose(m[k][0], (pa / va + pb / vb) / (1 / va + 1 / vb), rtol=0, atol=1e-9)
    for k in [k for k in b if k not in a][::7]:
        np.testing.assert_allclose(m[k][0], b[k][0], rtol=0, atol=1e-9)


def test_merge_refuses_a_dive_twice(two_results: Path, archive6: Path, tmp_path: Path) -> None:
    dive = find_dives(archive6)[0]
    extra = run_task(
        TaskSpec(
            dive, ("sigma_z_m=2",), two_results / dive.name / "sigma_z_m=2", two_results, cp_per_km=100.0
        )
    )
    assert extra.status == "done", extra.error
    with pytest.raises(BatchError, match="choose one settings combination"):
        merge_site_maps(two_results, "soquel-4", tmp_path / "x.zarr", [])
    with pytest.raises(BatchError, match="no complete results"):
        merge_site_maps(two_results, "no-such-site", tmp_path / "x.zarr", [])
    s = merge_site_maps(two_results, "soquel-4", tmp_path / "y.zarr", ["sigma_z_m=2"])
    assert s.dives == ["dive-1"]
