"""A dive's ``truth/`` is checked before it scores a run: one that is not seaspline's is
ignored with one warning line, flagged in metrics.json, and the run and its report complete."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from seaspline.cli import main
from seaspline.io.truth import TruthWarning, truth_problem, usable_truth


@pytest.fixture(scope="module")
def dive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("truth") / "dive"
    assert main(["simulate", "--site", "soquel-4", "--duration-s", "30", "--out", str(out)]) == 0
    return out


def _copy(dive: Path, where: Path) -> Path:
    shutil.copytree(dive, where)
    return where


def _samples(dive: Path) -> int:
    return len((dive / "samples.csv").read_text().splitlines()) - 1


def test_a_simulated_truth_is_usable(dive: Path) -> None:
    assert truth_problem(dive / "truth", _samples(dive)) is None
    assert usable_truth(dive, _samples(dive)) == (dive / "truth", None)
    assert truth_problem(dive / "no-such-truth", 10) is None  # no truth/: nothing to say


def test_each_kind_of_foreign_truth_is_named(dive: Path, tmp_path: Path) -> None:
    n = _samples(dive)
    cases = {}
    d = _copy(dive, tmp_path / "keys")
    np.savez(d / "truth" / "truth_terrain.npz", x=np.arange(4.0), z=np.zeros((4, 4)))
    cases[d] = "truth_terrain.npz has no east_m, north_m, up_m (it holds x, z)"
    d = _copy(dive, tmp_path / "shape")
    np.savez(
        d / "truth" / "truth_terrain.npz",
        east_m=np.arange(4.0),
        north_m=np.arange(3.0),
        up_m=np.zeros((4, 3)),
    )
    cases[d] = "up_m has shape (4, 3), not (north_m, east_m) = (3, 4)"
    d = _copy(dive, tmp_path / "uneven")
    e = np.array([0.0, 1.0, 3.0])
    np.savez(d / "truth" / "truth_terrain.npz", east_m=e, north_m=e, up_m=np.zeros((3, 3)))
    cases[d] = "east_m is not evenly spaced"
    d = _copy(dive, tmp_path / "not-npz")
    (d / "truth" / "truth_terrain.npz").write_text("terrain exported by another tool\n")
    cases[d] = "truth_terrain.npz cannot be read"
    d = _copy(dive, tmp_path / "rows")
    lines = (d / "truth" / "truth_samples.csv").read_text().splitlines()
    (d / "truth" / "truth_samples.csv").write_text("\n".join(lines[:-5]) + "\n")
    cases[d] = f"truth_samples.csv has {n - 5} rows for the dive's {n} samples"
    d = _copy(dive, tmp_path / "columns")
    (d / "truth" / "truth_samples.csv").write_text("time,x,y\n0,1,2\n")
    cases[d] = "truth_samples.csv has no column t_s, east_m, north_m, up_m"
    d = _copy(dive, tmp_path / "json")
    (d / "truth" / "truth.json").write_text('{"dem_offset_m": "1.5 m east"}')
    cases[d] = "truth.json: dem_offset_m is not two finite numbers"
    d = _copy(dive, tmp_path / "partial")
    (d / "truth" / "truth_samples.csv").unlink()
    cases[d] = "it has no truth_samples.csv"
    for folder, want in cases.items():
        got = truth_problem(folder / "truth", n)
        assert got is not None and want in got, (folder.name, got)
        with pytest.warns(TruthWarning, match="not a seaspline truth"):
            assert usable_truth(folder, n) == (None, got)


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    """The command line in its own process (pytest records warnings in process)."""
    argv = [sys.executable, "-m", "seaspline.cli", *args]
    return subprocess.run(argv, capture_output=True, text=True, check=False, timeout=300)


def test_a_run_and_its_report_ignore_another_tools_truth_with_a_warning(dive: Path, tmp_path: Path) -> None:
    other = _copy(dive, tmp_path / "dive")
    np.savez(other / "truth" / "truth_terrain.npz", x=np.arange(10.0), z=np.zeros((10, 10)))
    result = tmp_path / "result"
    proc = _cli("run", str(other), "--out", str(result), "--cp-per-km", "40")
    assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("seaspline run: warning: ") and "east_m" in err[0], err
    metrics = json.loads((result / "metrics.json").read_text())
    assert "truth" not in metrics and "has no east_m" in metrics["truth_ignored"]
    proc = _cli("report", str(result))
    assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("seaspline report: warning: "), err
    assert (result / "report.html").is_file() and not (result / "perpendicularity.png").exists()
