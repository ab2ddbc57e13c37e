"""Nothing lost: ``seaspline run`` and ``seaspline survey`` killed with SIGKILL at
random moments leave at their ``--out`` either the previous complete result or the new
complete one, never a mix and never nothing; a run that hits a full disk (a file-size limit)
fails with one clear line, exit 2, and the previous result intact."""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from seaspline.io.dive import read_dive

RESULT_FILES = {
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
KILLS = 10


def _run(dive: Path, out: Path, sigma_z_m: float) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "seaspline.cli",
            "run",
            str(dive),
            "--out",
            str(out),
            "--set",
            f"sigma_z_m={sigma_z_m}",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )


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
    root = tmp_path_factory.mktemp("crash")
    args = [
        "simulate",
        "--site",
        "soquel-4",
        "--duration-s",
        "120",
        "--seed",
        "3",
        "--out",
        str(root / "dive"),
    ]
    subprocess.run(
        [sys.executable, "-m", "seaspline.cli", *args],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    read_dive(root / "dive")
    return root / "dive"


@pytest.mark.slow
def test_run_killed_at_random_moments_leaves_the_old_or_the_new_complete_result(
    dive: Path, tmp_path: Path
) -> None:
    out = tmp_path / "result"
    first = _run(dive, out, 3.0)
    assert first.wait(timeout=120) == 0
    t0 = time.monotonic()
    assert _complete_sigma(out) == 3.0
    rng = np.random.default_rng(16)
    current = 3.0
    # How long a run takes here, to kill within it.
    probe = _run(dive, out, 2.5)
    assert probe.wait(timeout=120) == 0
    run_s = time.monotonic() - t0
    current = 2.5
    outcomes = {"old": 0, "new": 0}
    for k in range(KILLS):
        sigma = 1.0 + 0.1 * k
        proc = _run(dive, out, sigma)
        time.sleep(float(rng.uniform(0.2, 1.1 * run_s)))
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
        got = _complete_sigma(out)
        assert got in (current, sigma), (got, current, sigma)
        outcomes["new" if got == sigma else "old"] += 1
        current = got
    assert outcomes["old"] > 0  # the kills did land mid-run


@pytest.mark.slow
def test_a_full_disk_fails_with_one_line_and_keeps_the_previous_result(dive: Path, tmp_path: Path) -> None:
    out = tmp_path / "result"
    assert _run(dive, out, 3.0).wait(timeout=120) == 0

    def limit_file_size() -> None:
        # A disk that fills up: any file beyond 200 kB fails to grow (EFBIG, not a signal).
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (200_000, 200_000))

    proc = subprocess.run(
        [sys.executable, "-m", "seaspline.cli", "run", str(dive), "--out", str(out), "--set", "sigma_z_m=2"],
        preexec_fn=limit_file_size,
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONDONTWRITEBYTECODE": "1"},
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip() and "replaying" not in line]
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert "File too large" in lines[0] or "No space" in lines[0], lines[0]
    assert _complete_sigma(out) == 3.0
    # Nothing half-written is left beside it either.
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".result.")]
