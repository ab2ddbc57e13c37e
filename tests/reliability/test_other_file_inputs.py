"""Damaged DEM rasters, map stores, filter files, PD0 bytes and ROS bags: a valid result or a
clear error naming the file, from the reader and from the command line."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from tests.reliability.fuzz_helpers import broken, short_fuzz
from tests.shared_data import recording_or_skip

from seaspline.errors import DemError, MapStoreError
from seaspline.io.dem import Dem, read_dem, write_dem
from seaspline.io.map_store import load_map
from seaspline.reliability.cli_check import check_cli
from seaspline.reliability.memory import RSS_LIMIT_MB, big_inputs, check_big
from seaspline.reliability.seeds import dem, dive, map_store
from seaspline.reliability.targets import TARGETS


@pytest.mark.parametrize(
    ("target", "n_cases"), [("dem_tif", 30), ("dem_asc", 30), ("map", 30), ("filter", 30)]
)
def test_damaged_files_follow_the_outcome_rule(tmp_path: Path, target: str, n_cases: int) -> None:
    t = short_fuzz(tmp_path, target, n_cases)
    assert t.cases == n_cases
    assert t.failures == 0, broken(t)


@pytest.mark.parametrize(("target", "n_cases"), [("pd0", 40), ("rosbag", 10)])
def test_damaged_logs_follow_the_outcome_rule(tmp_path: Path, target: str, n_cases: int) -> None:
    recording = TARGETS[target].recording
    assert recording is not None
    recording_or_skip(recording)
    t = short_fuzz(tmp_path, target, n_cases)
    assert t.cases == n_cases and t.cli_cases == 1
    assert t.failures == 0, broken(t)


def test_an_absurd_dem_value_is_named_with_its_cell(tmp_path: Path) -> None:
    z = np.full((4, 5), -50.0)
    z[2, 3] = -9.5e61
    write_dem(Dem(np.arange(5.0), np.arange(4.0), z, "EPSG:32610"), tmp_path / "d.tif")
    with pytest.raises(DemError, match=r"d.tif: row 1 column 3: elevation -9.5e\+61 m is not plausible"):
        read_dem(tmp_path / "d.tif")


def test_a_corrupt_map_chunk_and_a_bad_value_name_the_store(tmp_path: Path) -> None:
    m = map_store(tmp_path)
    chunk = m / "window" / "state" / "c" / "0"
    chunk.write_bytes(chunk.read_bytes()[:7] + b"garbage")
    with pytest.raises(MapStoreError, match=r"map.zarr: damaged map store"):
        load_map(m)
    m = map_store(tmp_path / "b")
    meta = json.loads((m / "zarr.json").read_text())
    meta["attributes"]["plane_point"] = [0.0, 0.0, -1e400]
    (m / "zarr.json").write_text(json.dumps(meta))
    with pytest.raises(MapStoreError, match=r"map.zarr: invalid map store \(plane_point"):
        load_map(m)


def test_run_prints_its_summary_when_the_dive_is_too_short_for_smoothness(tmp_path: Path) -> None:
    d = dive(tmp_path)
    got = check_cli(
        [
            "run",
            str(d),
            "--dem",
            str(dem(tmp_path, ".tif")),
            "--out",
            str(tmp_path / "r"),
            "--cp-per-km",
            "50",
        ],
        tmp_path / "r",
        (),
    )
    assert got.kind == "ok", got.detail


@pytest.mark.parametrize("kind", ["dem", "filter", "pd0", "rosbag"])
def test_a_2_gb_sparse_file_is_rejected_in_bounded_memory(tmp_path: Path, kind: str) -> None:
    got = check_big(kind, big_inputs(tmp_path)[kind])
    assert "Error" in got.result and str(tmp_path) in got.result
    assert got.peak_rss_mb < RSS_LIMIT_MB


def test_a_cut_geotiff_gives_one_line_not_a_warning_and_an_error(tmp_path: Path) -> None:
    d, tif = dive(tmp_path), dem(tmp_path, ".tif")
    cut = tmp_path / "cut.tif"
    cut.write_bytes(tif.read_bytes()[:250])  # rasterio warns NotGeoreferenced, then fails
    got = check_cli(
        ["run", str(d), "--dem", str(cut), "--out", str(tmp_path / "r"), "--cp-per-km", "50"],
        tmp_path / "r",
        ("cut.tif",),
    )
    assert got.kind == "error", got.detail


def test_a_map_store_without_a_counter_names_the_store(tmp_path: Path) -> None:
    m = map_store(tmp_path)
    meta = json.loads((m / "zarr.json").read_text())
    del meta["attributes"]["stats"]["projection_failed"]
    (m / "zarr.json").write_text(json.dumps(meta))
    with pytest.raises(MapStoreError, match=r"map.zarr: invalid map store \(KeyError: 'projection_failed'\)"):
        load_map(m)


def test_a_filter_file_naming_an_unknown_compression_is_a_clear_error(tmp_path: Path) -> None:
    # Found by the coverage-guided fuzzer (zipfile raises NotImplementedError for it).
    from seaspline.errors import FilterFileError
    from seaspline.io.filter_file import load_filter
    from seaspline.reliability.seeds import filter_file

    path = filter_file(tmp_path)
    data = bytearray(path.read_bytes())
    central = data.find(b"PK\x01\x02")
    assert central > 0
    data[central + 10 : central + 12] = (99).to_bytes(2, "little")  # compression method 99
    path.write_bytes(bytes(data))
    with pytest.raises(FilterFileError, match=rf"{path.name}: cannot read filter file"):
        load_filter(path)


def test_a_filter_file_with_a_cut_array_header_is_a_clear_error(tmp_path: Path) -> None:
    # Found by the coverage-guided fuzzer (numpy's header parser raises tokenize.TokenError).
    import zipfile

    from seaspline.errors import FilterFileError
    from seaspline.io.filter_file import load_filter

    path = tmp_path / "cut.npz"
    header = b"{'descr': '<U18', 'fortran_order': False, 'shape': (\n"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("format.npy", b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header)
    with pytest.raises(FilterFileError, match=rf"{path.name}: cannot read filter file"):
        load_filter(path)


def test_a_missing_shared_recording_names_the_path_and_the_variable(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The pd0 and rosbag seeds read ``$SEASPLINE_DATA`` (an installed package has no clone beside
    it); where the recording is not there they say so in one line, not a bare FileNotFoundError."""
    from seaspline.errors import SharedDataNotFoundError
    from seaspline.reliability import seeds

    monkeypatch.setenv("SEASPLINE_DATA", str(tmp_path / "nowhere"))
    with pytest.raises(SharedDataNotFoundError, match=r"nowhere/pd0/RDI_withBT\.000.*SEASPLINE_DATA"):
        seeds.pd0(tmp_path)
    (tmp_path / "nowhere" / "pd0").mkdir(parents=True)
    (tmp_path / "nowhere" / "pd0" / "RDI_withBT.000").write_bytes(bytes(range(256)) * 100)
    assert seeds.pd0(tmp_path).read_bytes() == (bytes(range(256)) * 100)[: seeds.PD0_SEED_BYTES]
