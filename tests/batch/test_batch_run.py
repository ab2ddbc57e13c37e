"""``seaspline batch run`` on a LocalCluster: equal to ``seaspline run`` one by one, restartable
after the client is killed, and a corrupt dive reported without stopping the others."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from tests.shared_data import DATA

from seaspline.batch.archive import find_dives, parse_sweep, settings_grid
from seaspline.batch.run import REPORT_FILE, run_batch
from seaspline.batch.summary import complete_results
from seaspline.batch.tasks import TaskSpec, run_task
from seaspline.cli import main
from seaspline.errors import BatchError

SWEEP = ["sigma_z_m=2,3"]
PD0_LOG = DATA / "pd0" / "RDI_withBT.000"
A50_BAG = PD0_LOG.parents[1] / "waterlinked" / "dvl_slow_rectangle.bag"


def seaspline(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "seaspline.cli", *args], capture_output=True, text=True, check=False
    )


def test_grid_and_archive(archive6: Path, tmp_path: Path) -> None:
    axes = parse_sweep(["sigma_z_m=1,2", "relief_sigma_m=0.05,0.1,0.2"])
    grid = settings_grid(axes)
    assert len(grid) == 6 and grid[0] == ("sigma_z_m=1", "relief_sigma_m=0.05")
    assert settings_grid([]) == [()]
    with pytest.raises(BatchError, match="no_such"):
        parse_sweep(["no_such=1"])
    with pytest.raises(BatchError, match="twice"):
        parse_sweep(["sigma_z_m=1", "sigma_z_m=2"])
    (tmp_path / "a" / "b").mkdir(parents=True)
    (tmp_path / "a" / "b" / "LOG.PD0").write_bytes(b"")
    (tmp_path / "x.mcap").write_bytes(b"")
    shutil.copytree(archive6 / "dive-1", tmp_path / "a" / "dive-1")
    found = [(d.name, d.kind) for d in find_dives(tmp_path)]
    assert found == [("a/b/LOG.PD0", "pd0"), ("a/dive-1", "dive"), ("x.mcap", "rosbag")]


@pytest.mark.slow  # 42-50 s: twelve replays on a LocalCluster and in-process
def test_local_cluster_equals_seaspline_run(archive6: Path, tmp_path: Path) -> None:
    out = tmp_path / "batch"
    report = run_batch(archive6, out, SWEEP, workers=2)
    assert report.workers == 2
    assert (report.count("done"), report.count("skipped"), report.count("failed")) == (12, 0, 0)
    assert len(list(complete_results(out))) == 12
    # Each setting on two of the six dives run again in this process (all twelve took 47 s of
    # the slow tier on 2026-12-25; a task that differs from the command line differs on any).
    for dive in sorted(archive6.iterdir())[::3]:
        for value in ("2", "3"):
            single = tmp_path / "single" / f"{dive.name}-{value}"
            # In this process: the command line's own path, without an interpreter start
            # (and the scipy import) for each of the twelve.
            assert main(["run", str(dive), "--out", str(single), "--set", f"sigma_z_m={value}"]) == 0
            batch = out / dive.name / f"sigma_z_m={value}"
            for name in ("commands.csv", "dvl_commands.csv", "dvl_lowpass_commands.csv"):
                assert (batch / name).read_bytes() == (single / name).read_bytes(), (batch, name)
            assert json.loads((batch / "run.json").read_text()) == json.loads(
                (single / "run.json").read_text()
            )


def _complete(out: Path) -> int:
    return len(list(complete_results(out))) if out.exists() else 0


@pytest.mark.slow  # a kill run, 15-22 s
def test_kill_client_then_only_unfinished_tasks_run(archive6: Path, tmp_path: Path) -> None:
    out = tmp_path / "batch"
    cmd = [sys.executable, "-m", "seaspline.cli", "batch", "run", str(archive6), "--out", str(out)]
    # A fixed density: this tests the restart, not the bank.
    cmd += ["--set", SWEEP[0], "--workers", "1", "--cp-per-km", "50"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while _complete(out) < 3 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        assert proc.poll() is None, "the batch finished before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)  # the client (with its scheduler) dies mid-batch
        proc.wait()
    finally:
        # The LocalCluster's worker processes are in the session we started: end them too, so
        # no task finishes after the count below.
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
    time.sleep(0.5)
    finished = _complete(out)
    assert 3 <= finished < 12
    assert not (out / REPORT_FILE).exists()  # the killed client never wrote its report
    p = seaspline(
        "batch",
        "run",
        str(archive6),
        "--out",
        str(out),
        "--set",
        SWEEP[0],
        "--workers",
        "1",
        "--cp-per-km",
        "50",
    )
    assert p.returncode == 0, p.stderr
    report = json.loads((out / REPORT_FILE).read_text())
    assert (report["tasks"], report["done"], report["skipped"], report["failed"]) == (
        12,
        12 - finished,
        finished,
        0,
    )
    assert f"12 tasks: {12 - finished} run, {finished} already complete, 0 failed" in p.stdout
    assert _complete(out) == 12


def test_failed_task_reported_others_complete(archive6: Path, tmp_path: Path) -> None:
    archive = tmp_path / "archive"
    for name in ("dive-1", "dive-2"):
        shutil.copytree(archive6 / name, archive / name)
    shutil.copytree(archive6 / "dive-3", archive / "bad-json")
    (archive / "bad-json" / "dive.json").write_text('{"format": "seaspline-dive/1", "dvl": ')
    shutil.copytree(archive6 / "dive-4", archive / "bad-samples")
    samples = archive / "bad-samples" / "samples.csv"
    lines = samples.read_text().splitlines(keepends=True)
    cells = lines[40].split(",")
    cells[2] = "abc"
    lines[40] = ",".join(cells)
    samples.write_text("".join(lines))
    out = tmp_path / "batch"
    # A fixed density: this tests the failure report, not the bank (12.5 s with it, 2026-12-25).
    p = seaspline("batch", "run", str(archive), "--out", str(out), "--workers", "1", "--cp-per-km", "50")
    assert p.returncode == 1, p.stderr
    report = json.loads((out / REPORT_FILE).read_text())
    status = {o["key"]: (o["status"], o["error"]) for o in report["outcomes"]}
    assert status["dive-1 [default]"] == ("done", "")
    assert status["dive-2 [default]"] == ("done", "")
    assert status["bad-json [default]"][0] == "failed"
    assert (
        "DiveFormatError" in status["bad-json [default]"][1]
        and "dive.json" in status["bad-json [default]"][1]
    )
    assert status["bad-samples [default]"][0] == "failed"
    assert (
        "samples.csv:41" in status["bad-samples [default]"][1]
        and "not a number" in status["bad-samples [default]"][1]
    )
    assert "failed bad-json [default]: DiveFormatError" in p.stdout
    assert sorted(r.parent.name for r in complete_results(out)) == ["dive-1", "dive-2"]
    assert not (out / "bad-json").exists()


@pytest.mark.skipif(not PD0_LOG.exists(), reason=f"{PD0_LOG} not found")
def test_pd0_log_imported_by_the_task(tmp_path: Path) -> None:
    shutil.copy(PD0_LOG, tmp_path / PD0_LOG.name)
    (dive,) = find_dives(tmp_path)
    out = tmp_path / "batch"
    spec = TaskSpec(dive, (), out / "log" / "default", out, init="online")
    outcome = run_task(spec)
    assert outcome.status == "done", outcome.error
    assert (out / "_imported" / PD0_LOG.name / "dive.json").is_file()
    assert run_task(spec).status == "skipped"
    # The default --init auto is online for a log: the same result, not rerun.
    assert run_task(TaskSpec(dive, (), out / "log" / "default", out)).status == "skipped"
    failed = run_task(TaskSpec(dive, (), out / "log" / "dem", out, init="dem"))
    assert failed.status == "failed" and "PipelineError" in failed.error


@pytest.mark.skipif(not A50_BAG.exists(), reason=f"{A50_BAG} not found")
def test_a_bag_without_heading_fails_with_advice_batch_run_can_follow(tmp_path: Path) -> None:
    shutil.copy(A50_BAG, tmp_path / A50_BAG.name)
    (dive,) = find_dives(tmp_path)
    out = tmp_path / "batch"
    failed = run_task(TaskSpec(dive, (), out / "bag" / "default", out))
    assert failed.status == "failed" and failed.error.startswith("NoHeadingError: "), failed.error
    # batch run has no --assume-heading-deg: the advice is the import, which has.
    assert "give --assume-heading-deg" not in failed.error
    advice = f"seaspline import rosbag {tmp_path / A50_BAG.name} --out DIVE --assume-heading-deg"
    assert advice in failed.error
    assert "\n" not in failed.error
    imported = out / "_imported"
    assert not imported.exists() or not any(imported.iterdir())  # nothing half-imported


def test_auto_init_resumes_a_result_run_with_the_dems_init(archive6: Path, tmp_path: Path) -> None:
    # A dive with a DEM: --init auto is dem, so a result of --init dem is this task's; online is not.
    (dive,) = [d for d in find_dives(archive6) if d.name == "dive-1"]
    out = tmp_path / "batch"
    result = out / "dive-1" / "default"
    assert run_task(TaskSpec(dive, (), result, out, init="dem", cp_per_km=50.0)).status == "done"
    assert json.loads((result / "task.json").read_text())["init"] == "dem"
    assert run_task(TaskSpec(dive, (), result, out, cp_per_km=50.0)).status == "skipped"
    online = run_task(TaskSpec(dive, (), result, out, init="online", cp_per_km=50.0))
    assert online.status == "failed" and "--init dem" in online.error


def test_a_result_of_another_density_is_reported_not_reused(archive6: Path, tmp_path: Path) -> None:
    (dive,) = [d for d in find_dives(archive6) if d.name == "dive-1"]
    out = tmp_path / "batch"
    fixed = TaskSpec(dive, (), out / "dive-1" / "default", out, cp_per_km=50.0)
    assert run_task(fixed).status == "done"
    assert json.loads((out / "dive-1" / "default" / "metrics.json").read_text())["cp_per_km"] == 50.0
    assert run_task(fixed).status == "skipped"
    before = (out / "dive-1" / "default" / "metrics.json").read_bytes()
    auto = run_task(TaskSpec(dive, (), out / "dive-1" / "default", out))
    assert auto.status == "failed" and "--cp-per-km 50.0" in auto.error and "another --out" in auto.error
    assert (out / "dive-1" / "default" / "metrics.json").read_bytes() == before
