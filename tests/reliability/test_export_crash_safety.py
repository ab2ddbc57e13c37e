"""Nothing lost in the exports and imports: ``seaspline export-map`` (GeoTIFF), ``seaspline
export mcap``, ``seaspline import pd0`` and ``seaspline import rosbag`` (dive folders), killed
with SIGKILL at random moments while replacing an earlier output, leave at ``--out`` byte for
byte the old complete output or the new complete one; on a full disk (a file-size limit) each
fails with one line naming the error, exit 2, the previous output unchanged and nothing left
beside it.

Kills per test: ``SEASPLINE_KILLS`` (default 10; tests/reliability/kill_harness.py)."""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Callable
from pathlib import Path

import pytest
from tests.reliability.kill_harness import (
    SEASPLINE,
    alternate_and_kill,
    digest,
    error_lines,
    exactly_one_of,
    kill_count,
    litter,
    run_disk_full,
    simulated_dive,
)
from tests.shared_data import DATA

PD0_LOGS = (DATA / "pd0" / "winriver02_transect.PD0", DATA / "pd0" / "RDI_withBT.000")
BAGS = (DATA / "waterlinked" / "dvl_fast_rectangle.bag", DATA / "waterlinked" / "dvl_slow_rectangle.bag")
needs_pd0 = pytest.mark.skipif(
    not all(p.exists() for p in PD0_LOGS),
    reason=f"real PD0 logs not found in {DATA / 'pd0'} (set SEASPLINE_DATA)",
)
needs_bags = pytest.mark.skipif(
    not all(p.exists() for p in BAGS),
    reason=f"Water Linked recordings not found in {DATA / 'waterlinked'} (set SEASPLINE_DATA)",
)

Command = Callable[[Path], list[str]]


@pytest.fixture(scope="module")
def results(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """Two results of one simulated dive (sigma_z_m 3 and 2.5), each with its map.zarr."""
    root = tmp_path_factory.mktemp("exports")
    dive = simulated_dive(root / "dive")
    out = []
    for sigma_m in (3.0, 2.5):
        res = root / f"result-{sigma_m:g}"
        argv = [
            *SEASPLINE,
            "run",
            str(dive),
            "--out",
            str(res),
            "--cp-per-km",
            "50",
            "--set",
            f"sigma_z_m={sigma_m}",
        ]
        subprocess.run(argv, check=True, capture_output=True)
        out.append(res)
    return out[0], out[1]


def _export_map(result: Path, resolution_m: float) -> Command:
    # The box keeps the raster 1.2 km wide (NODATA beyond the DEM and the track): without it
    # the export is cropped to the cells with data and written too fast to be killed mid-way.
    return lambda out: [
        *SEASPLINE,
        "export-map",
        str(result),
        "--out",
        str(out),
        "--resolution-m",
        str(resolution_m),
        "--box",
        *("-450", "-450", "750", "750"),
    ]


def _export_mcap(result: Path) -> Command:
    return lambda out: [*SEASPLINE, "export", "mcap", str(result), "--out", str(out)]


def _import_pd0(log: Path) -> Command:
    # --overwrite: each command replaces the other's dive (refused without it).
    return lambda out: [*SEASPLINE, "import", "pd0", str(log), "--out", str(out), "--overwrite"]


def _import_rosbag(bag: Path) -> Command:
    return lambda out: [
        *SEASPLINE,
        "import",
        "rosbag",
        str(bag),
        "--out",
        str(out),
        "--assume-heading-deg",
        "0",
        "--overwrite",
    ]


def _references(commands: list[Command], folder: Path, name: str) -> list[dict[str, str]]:
    """Each command's complete output, written once uninterrupted (``folder``/ref-I-``name``)."""
    refs = []
    for i, command in enumerate(commands):
        ref = folder / f"ref-{i}-{name}"
        subprocess.run(command(ref), check=True, capture_output=True)
        refs.append(digest(ref))
    assert refs[0] and refs[1] and refs[0] != refs[1]
    return refs


def _kill_test(writer: str, commands: list[Command], tmp_path: Path, name: str, seed: int) -> None:
    refs = _references(commands, tmp_path, name)
    target = tmp_path / name
    ref0 = tmp_path / f"ref-0-{name}"
    (shutil.copytree if ref0.is_dir() else shutil.copyfile)(ref0, target)
    tally = alternate_and_kill(writer, commands, target, exactly_one_of(refs), kill_count(), seed)
    print(tally.line())
    assert not tally.lost, tally.lost
    assert tally.old + tally.new + tally.finished == tally.kills == kill_count()


def _writers(results: tuple[Path, Path]) -> dict[str, tuple[list[Command], str]]:
    """Each writer: its two commands, for two distinguishable outputs (the GeoTIFFs are 6 and
    12 MB, so that writing one takes some milliseconds: a 1.2 km box, 2 and 1.4 m cells), and
    its output's name."""
    return {
        "export-map": ([_export_map(results[0], 2.0), _export_map(results[0], 1.4)], "map.tif"),
        "export mcap": ([_export_mcap(results[0]), _export_mcap(results[1])], "dive.mcap"),
        "import pd0": ([_import_pd0(PD0_LOGS[0]), _import_pd0(PD0_LOGS[1])], "pd0-dive"),
        "import rosbag": ([_import_rosbag(BAGS[0]), _import_rosbag(BAGS[1])], "bag-dive"),
    }


WRITERS = [
    pytest.param("export-map"),
    pytest.param("export mcap"),
    pytest.param("import pd0", marks=needs_pd0),
    pytest.param("import rosbag", marks=needs_bags),
]


@pytest.mark.slow
@pytest.mark.parametrize("writer", WRITERS)
def test_killed_at_random_moments_leaves_the_old_or_the_new_complete_output(
    results: tuple[Path, Path], tmp_path: Path, writer: str
) -> None:
    commands, name = _writers(results)[writer]
    _kill_test(writer, commands, tmp_path, name, seed=sorted(_writers(results)).index(writer) + 20)


@pytest.mark.slow
@pytest.mark.parametrize("writer", WRITERS)
def test_a_full_disk_fails_with_one_line_and_keeps_the_previous_output(
    results: tuple[Path, Path], tmp_path: Path, writer: str
) -> None:
    commands, name = _writers(results)[writer]
    target = tmp_path / name
    subprocess.run(commands[0](target), check=True, capture_output=True)
    before = digest(target)
    # Every output here has a file over 50 kB (the GeoTIFF, the MCAP, samples.csv).
    proc = run_disk_full(commands[1](target), 50_000)
    assert proc.returncode == 2, proc.stderr
    lines = error_lines(proc.stderr)
    print(f"disk full, {writer}: exit {proc.returncode}: {lines}")
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr[:3000]
    assert lines[0].startswith("seaspline ") and "File too large" in lines[0], lines[0]
    assert digest(target) == before
    assert not litter(target)
