"""Nothing lost: ``seaspline run`` and ``seaspline survey`` killed with SIGKILL at
random moments leave at their ``--out`` either the previous complete result or the new
complete one, never a mix and never nothing; a run that hits a full disk (a file-size limit)
fails with one clear line, exit 2, and the previous result intact.

Kills per test: ``SEASPLINE_KILLS`` (default 10; tests/reliability/kill_harness.py)."""

from __future__ import annotations

import json
import shutil
import subprocess
from collections.abc import Callable
from pathlib import Path

import numpy as np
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

from seaspline.io.dive import read_dive

RESULT_FILES = {
    "bias.csv",
    "commands.csv",
    "dvl_commands.csv",
    "dvl_lowpass_commands.csv",
    "map.npz",
    "map.zarr",
    "map_history.npz",
    "metrics.json",
    "ranges.npz",
    "run.json",
}


def _run_argv(dive: Path, out: Path, sigma_z_m: float) -> list[str]:
    # A fixed density: the harness tests the writes, not the bank of --cp-per-km auto.
    return [
        *SEASPLINE,
        "run",
        str(dive),
        "--out",
        str(out),
        "--cp-per-km",
        "50",
        "--set",
        f"sigma_z_m={sigma_z_m}",
    ]


def _run_command(dive: Path, sigma_z_m: float) -> Callable[[Path], list[str]]:
    return lambda out: _run_argv(dive, out, sigma_z_m)


def _run(dive: Path, out: Path, sigma_z_m: float) -> None:
    subprocess.run(_run_argv(dive, out, sigma_z_m), check=True, capture_output=True, timeout=120)


def _complete_sigma(out: Path) -> float:
    """The sigma_z_m of the complete result at ``out`` (asserting it is complete)."""
    assert {p.name for p in out.iterdir()} == RESULT_FILES, sorted(p.name for p in out.iterdir())
    metrics = json.loads((out / "metrics.json").read_text())
    run = json.loads((out / "run.json").read_text())
    rows = (out / "commands.csv").read_text().splitlines()
    assert len(rows) == metrics["samples"] + 1 and rows[-1].count(",") == rows[0].count(",")
    with np.load(out / "map.npz") as z:
        assert z.files
    return float(run["config"]["filter_overrides"]["sigma_z_m"])


@pytest.fixture(scope="module")
def dive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = simulated_dive(tmp_path_factory.mktemp("crash") / "dive")
    read_dive(out)
    return out


@pytest.mark.slow
def test_run_killed_at_random_moments_leaves_the_old_or_the_new_complete_result(
    dive: Path, tmp_path: Path
) -> None:
    out = tmp_path / "result"
    sigmas_m = (3.0, 2.5)
    _run(dive, out, sigmas_m[0])

    def identify(path: Path) -> int:
        return sigmas_m.index(_complete_sigma(path))

    commands = [_run_command(dive, s) for s in sigmas_m]
    tally = alternate_and_kill("run", commands, out, identify, kill_count(), seed=16)
    print(tally.line())
    assert not tally.lost, tally.lost
    assert tally.old > 0  # the kills did land mid-run


@pytest.mark.slow
def test_survey_killed_at_random_moments_leaves_the_old_or_the_new_complete_survey(tmp_path: Path) -> None:
    def survey(seed: int) -> Callable[[Path], list[str]]:
        return lambda out: [
            *SEASPLINE,
            "survey",
            "--site",
            "soquel-4",
            "--controller",
            "spline",
            "--duration-s",
            "30",
            "--seed",
            str(seed),
            # A small camera: what is written, not how it is rendered, is under test.
            "--camera",
            "64x48",
            "--out",
            str(out),
        ]

    commands = [survey(1), survey(2)]
    refs = []
    for i, command in enumerate(commands):
        subprocess.run(command(tmp_path / f"ref-{i}"), check=True, stdout=subprocess.DEVNULL)
        refs.append(digest(tmp_path / f"ref-{i}"))
    assert refs[0] != refs[1] and "survey_metrics.json" in refs[0] and "survey.html" in refs[0]
    out = tmp_path / "survey"
    shutil.copytree(tmp_path / "ref-0", out)
    tally = alternate_and_kill("survey", commands, out, exactly_one_of(refs), kill_count(), seed=17)
    print(tally.line())
    assert not tally.lost, tally.lost
    assert tally.old > 0


@pytest.mark.slow
def test_a_full_disk_fails_with_one_line_and_keeps_the_previous_result(dive: Path, tmp_path: Path) -> None:
    out = tmp_path / "result"
    _run(dive, out, 3.0)

    # A disk that fills up: any file beyond 200 kB fails to grow.
    proc = run_disk_full(_run_argv(dive, out, 2.0), 200_000, timeout_s=120)
    assert proc.returncode == 2, proc.stderr
    lines = error_lines(proc.stderr, progress=("replaying",))
    print(f"disk full, run: exit {proc.returncode}: {lines}")
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert "File too large" in lines[0] or "No space" in lines[0], lines[0]
    assert _complete_sigma(out) == 3.0
    # Nothing half-written is left beside it either.
    assert not litter(out)
