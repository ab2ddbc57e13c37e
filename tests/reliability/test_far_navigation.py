"""Navigation 400 km away, through the command line in bounded memory: each run is a
``seaspline`` subprocess with a 2 GB address-space cap (a regression fails fast instead of
taking the machine) and its own peak RSS (``VmHWM``) under
:data:`~seaspline.reliability.memory.RSS_BOUND_MB`. A jump beyond ``screen.nav_reset_m`` restarts
the map (``nav_reset``) instead of dragging its window 400 km. (The first sample 400 km away:
tests/replay/test_pipeline.py.)"""

from __future__ import annotations

import json
import shutil
import struct
from pathlib import Path

import numpy as np
import pytest
from tests.io.test_pd0 import synthetic_log

from seaspline.io.dive import Dive, read_dive
from seaspline.reliability.cli_check import check_cli
from seaspline.reliability.memory import RSS_BOUND_MB
from seaspline.sim import SimConfig, simulate_dive

FAR_M = 4.0e5
#: The hard cap of each run (MB): a run that drags the map across the jump fails here.
CAP_MB = 2048.0


@pytest.fixture(scope="module")
def dive(tmp_path_factory: pytest.TempPathFactory) -> Dive:
    out = tmp_path_factory.mktemp("far") / "dive"
    simulate_dive(SimConfig(site="soquel-4", duration_s=240.0, seed=5), out)
    return read_dive(out)


def _run(argv: list[str], out: Path) -> float:
    got = check_cli(argv, out, (), timeout_s=300.0, address_space_mb=CAP_MB)
    assert got.kind == "ok", got
    assert got.peak_rss_mb < RSS_BOUND_MB, got
    print(f"seaspline {argv[0]}: peak RSS {got.peak_rss_mb:.0f} MB")
    return got.peak_rss_mb


@pytest.mark.slow
def test_a_dive_that_jumps_400_km_and_back_restarts_the_map_twice_in_bounded_memory(
    dive: Dive, tmp_path: Path
) -> None:
    jumped = tmp_path / "dive"
    shutil.copytree(dive.path, jumped)
    lines = (jumped / "samples.csv").read_text().splitlines()
    header = lines[0].split(",")
    n = len(lines) - 1
    away = range(n // 2, n // 2 + 50)  # 10 s 400 km off (5 Hz), then back
    for i in away:
        row = lines[1 + i].split(",")
        for col in ("east_m", "north_m"):
            row[header.index(col)] = repr(float(row[header.index(col)]) + FAR_M)
        lines[1 + i] = ",".join(row)
    (jumped / "samples.csv").write_text("\n".join(lines) + "\n")
    out = tmp_path / "run"
    _run(["run", str(jumped), "--init", "dem", "--out", str(out)], out)
    metrics = json.loads((out / "metrics.json").read_text())
    detected = metrics["faults"]["detected"]
    # There (after nav_reset_pings agree) and back: two restarts, never a window across.
    assert detected["nav_reset"]["count"] == 2, detected
    cp = np.load(out / "map.npz")["control_points"]
    span = max(float(np.ptp(cp[..., 0])), float(np.ptp(cp[..., 1])))
    assert span < 0.1 * FAR_M, span


def _gga_moved(data: bytes, ensembles: range, d_lat_deg: float) -> bytes:
    """``data`` with the GGA latitude of ``ensembles`` moved by ``d_lat_deg`` (checksums redone)."""
    out, pos, k = bytearray(), 0, 0
    while pos < len(data):
        size = int.from_bytes(data[pos + 2 : pos + 4], "little")
        e = bytearray(data[pos : pos + size])
        if k in ensembles:
            at = e.index(b"$GPGGA") + 17  # the latitude (float64) of the WinRiver II GGA block
            (lat,) = struct.unpack("<d", e[at : at + 8])
            e[at : at + 8] = struct.pack("<d", lat + d_lat_deg)
        out += e + (sum(e) & 0xFFFF).to_bytes(2, "little")
        pos += size + 2
        k += 1
    return bytes(out)


@pytest.mark.slow
def test_a_pd0_log_whose_first_fix_is_400_km_away_imports_and_runs_in_bounded_memory(
    tmp_path: Path,
) -> None:
    log = synthetic_log("earth", gps=True)
    pd0 = tmp_path / "far.pd0"
    pd0.write_bytes(_gga_moved(log.data, range(1), FAR_M / 111_000.0))
    dive_dir = tmp_path / "dive"
    _run(["import", "pd0", str(pd0), "--out", str(dive_dir)], dive_dir)
    north = read_dive(dive_dir).samples.north_m
    assert north[0] - north[1] > 0.9 * FAR_M  # the fix was taken in as it is
    out = tmp_path / "run"
    _run(["run", str(dive_dir), "--init", "online", "--out", str(out)], out)
    detected = json.loads((out / "metrics.json").read_text())["faults"]["detected"]
    assert detected["nav_reset"]["count"] == 1, detected
