"""The fuzz targets: for each reader, its seed, the file(s) to damage, the in-process call
and the command line that reads it."""

from __future__ import annotations

import random
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from seaspline.reliability import seeds
from seaspline.reliability.mutate import mutate


@dataclass(frozen=True)
class Target:
    """One reader under test.

    Parameters
    ----------
    name
        The ``--target`` name.
    make_seed
        Writes the valid seed into a folder and returns its path.
    damage
        Paths inside a folder seed that may be damaged (empty: the seed is one file).
    read
        The library reader, called in-process on the damaged input (a file or folder) and a
        scratch folder for any output.
    cli
        The command line (after ``seaspline``) for a damaged input, an output folder and the
        seeds folder; None when no command reads this input from a file.
    binary
        Only byte damage (no number or line edits).
    expected
        Names of the exception classes allowed (empty: any SeasplineError or OSError).
    recording
        The third-party recording the seed is cut from, relative to the shared data folder
        (:func:`seaspline.reliability.seeds.shared_data`); None for a seed made from nothing.
    damage_from
        Where in a one-file seed's bytes the damage starts (the bytes before are kept): a
        function of the seed's bytes; None for anywhere. For a file whose head is most of
        it (a GSF's attitude records before its pings), so that the damage reaches the records
        the reader decodes hardest.
    """

    name: str
    make_seed: Callable[[Path], Path]
    read: Callable[[Path, Path], object]
    damage: tuple[str, ...] = ()
    cli: Callable[[Path, Path, Path], list[str]] | None = None
    binary: bool = False
    expected: tuple[str, ...] = ()
    recording: str | None = None
    damage_from: Callable[[bytes], int] | None = None


def damaged_copy(target: Target, seed: Path, case_dir: Path, rng: random.Random) -> tuple[Path, str]:
    """Copy ``seed`` into ``case_dir`` and damage one of its files; returns the copy and what
    was done (``file: mutations``)."""
    case_dir.mkdir(parents=True, exist_ok=True)
    copy = case_dir / seed.name
    if seed.is_dir():
        shutil.copytree(seed, copy)
        rel = rng.choice(target.damage)
        victim = copy / rel
    else:
        shutil.copyfile(seed, copy)
        rel, victim = seed.name, copy
    data = victim.read_bytes()
    start = 0 if target.damage_from is None or seed.is_dir() else min(target.damage_from(data), len(data))
    tail, how = mutate(data[start:], rng, binary=target.binary)
    victim.write_bytes(data[:start] + tail)
    return copy, f"{rel}: {how}" + (f" (from byte {start})" if start else "")


def _read_dive(path: Path, out: Path) -> object:
    from seaspline.io.dive import read_dive

    return read_dive(path)


def _read_dem(path: Path, out: Path) -> object:
    from seaspline.io.dem import read_dem

    return read_dem(path)


def _read_map(path: Path, out: Path) -> object:
    from seaspline.io.map_store import load_map

    return load_map(path)


def _read_filter(path: Path, out: Path) -> object:
    from seaspline.io.filter_file import load_filter

    return load_filter(path)


def _read_waterlinked(path: Path, out: Path) -> object:
    """Every line of the file through ``parse_report``; the first error stops."""
    from seaspline.io.waterlinked import parse_report

    return [parse_report(line) for line in path.read_bytes().splitlines() if line.strip()]


def _read_pd0(path: Path, out: Path) -> object:
    """The bytes through ``read_pd0`` and through ``Pd0Stream`` in uneven chunks; both must
    give the same ensemble count and counters."""
    from seaspline._core import Pd0Stream, read_pd0

    data = path.read_bytes()
    whole = read_pd0(data)
    stream = Pd0Stream()
    rng = random.Random(len(data))
    i, n_stream = 0, 0
    while i < len(data):
        step = rng.randint(1, 4096)
        n_stream += len(stream.feed(data[i : i + step])["number"])
        i += step
    n_stream += len(stream.finish()["number"])
    if n_stream != len(whole["number"]):
        raise RuntimeError(f"Pd0Stream gave {n_stream} ensembles, read_pd0 {len(whole['number'])}")
    return whole


def _read_multibeam(path: Path, out: Path) -> object:
    """``seaspline import multibeam``'s import (XTF or GSF by the first bytes) into a dive."""
    from seaspline.io.multibeam import import_multibeam

    return import_multibeam(path, out / "dive")


def _multibeam_cli(path: Path, out: Path, seeds_dir: Path) -> list[str]:
    return ["import", "multibeam", str(path), "--out", str(out)]


def _read_rosbag(path: Path, out: Path) -> object:
    from seaspline.io.rosbag_import import import_rosbag

    return import_rosbag(path, out / "dive", assume_heading_deg=0.0)


TARGETS: dict[str, Target] = {
    t.name: t
    for t in (
        Target(
            "dive",
            seeds.dive,
            _read_dive,
            damage=("dive.json", "samples.csv"),
            cli=lambda p, out, s: ["run", str(p), "--dem", str(s / "dem.tif"), "--out", str(out)],
        ),
        Target(
            "dem_tif",
            lambda d: seeds.dem(d, ".tif"),
            _read_dem,
            cli=lambda p, out, s: ["run", str(s / "dive"), "--dem", str(p), "--out", str(out)],
            binary=True,
        ),
        Target("dem_asc", lambda d: seeds.dem(d, ".asc"), _read_dem),
        Target(
            "map",
            seeds.map_store,
            _read_map,
            damage=(
                "zarr.json",
                "window/state/zarr.json",
                "window/state/c/0",
                "window/covariance/c/0/0",
                "tiles/keys/zarr.json",
                "tiles/keys/c/0/0",
            ),
            cli=lambda p, out, s: [
                "run",
                str(s / "dive"),
                "--dem",
                str(s / "dem.tif"),
                "--map",
                str(p),
                "--out",
                str(out),
            ],
        ),
        Target("filter", seeds.filter_file, _read_filter, binary=True),
        Target(
            "waterlinked",
            seeds.waterlinked_lines,
            _read_waterlinked,
            expected=("WaterLinkedFormatError",),
        ),
        Target(
            "pd0",
            seeds.pd0,
            _read_pd0,
            cli=lambda p, out, s: ["import", "pd0", str(p), "--out", str(out)],
            binary=True,
            recording=seeds.PD0_RECORDING,
        ),
        Target(
            "rosbag",
            seeds.rosbag,
            _read_rosbag,
            cli=lambda p, out, s: [
                "import",
                "rosbag",
                str(p),
                "--out",
                str(out),
                "--assume-heading-deg",
                "0",
            ],
            binary=True,
            recording=seeds.ROSBAG_RECORDING,
        ),
        Target(
            "xtf",
            seeds.xtf,
            _read_multibeam,
            cli=_multibeam_cli,
            binary=True,
            recording=seeds.XTF_RECORDING,
        ),
        # libgsf (C) reads these: each case is a process of its own (case_process), so a crash in
        # it is a case's "crash", not the harness's.
        Target(
            "gsf",
            seeds.gsf,
            _read_multibeam,
            cli=_multibeam_cli,
            binary=True,
            recording=seeds.GSF_RECORDING,
        ),
        Target(
            "gsf_pings",
            seeds.gsf,
            _read_multibeam,
            cli=_multibeam_cli,
            binary=True,
            recording=seeds.GSF_RECORDING,
            damage_from=seeds.gsf_first_ping,
        ),
    )
}
