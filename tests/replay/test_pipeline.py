"""The causal replay pipeline and its result folder."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from seaspline.io.atomic import atomic_open
from seaspline.io.dive import Dive, read_dive
from seaspline.replay.pipeline import PipelineError, RunConfig, run_dive
from seaspline.replay.results import command_columns, write_result
from seaspline.sim import SimConfig, simulate_dive


@pytest.fixture(scope="module")
def dive(tmp_path_factory: pytest.TempPathFactory) -> Dive:
    out = tmp_path_factory.mktemp("pipe") / "dive"
    simulate_dive(SimConfig(site="soquel-4", duration_s=240.0, seed=5), out)
    return read_dive(out)


@pytest.mark.parametrize("init", ["dem", "online"])
def test_no_step_looks_at_the_future(dive: Dive, init: str) -> None:
    n = 400
    cfg = RunConfig(init=init, cp_per_km=50.0)  # type: ignore[arg-type]
    full = run_dive(dive, cfg)
    part = run_dive(dive.rows(slice(0, n)), cfg)
    a = command_columns(full.t_s[:n], full.records.spline[:n])
    b = command_columns(part.t_s, part.records.spline)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_online_init_has_no_command_before_the_first_swath(dive: Dive) -> None:
    res = run_dive(dive, RunConfig(init="online", cp_per_km=50.0, online_swath_s=30.0))
    valid = np.array([c.valid for c in res.records.spline])
    t = res.t_s - res.t_s[0]
    assert not valid[t < 30.0 - 1e-9].any()
    assert valid[t > 31.0].mean() > 0.99
    assert res.init_time_s == pytest.approx(res.t_s[0] + 30.0, abs=0.21)


def test_online_init_takes_its_swath_from_the_first_bottom_lock(dive: Dive) -> None:
    # A log that begins at the surface: 60 s without a range. The map starts after 30 s of
    # bottom lock, from the swath's planes, not from the first ping that has one.
    t = dive.samples.t_s - dive.samples.t_s[0]
    ranges = dive.samples.ranges_m.copy()
    dive.samples.ranges_m[t < 60.0] = np.nan
    try:
        res = run_dive(dive, RunConfig(init="online", cp_per_km=50.0, online_swath_s=30.0))
    finally:
        dive.samples.ranges_m[:] = ranges
    # The first ping at 60 s has lock (a dropout or two would move it by 0.2 s each).
    assert res.init_time_s - res.t_s[0] == pytest.approx(90.0, abs=0.5)
    valid = np.array([c.valid for c in res.records.spline])
    assert not valid[t < 90.0 - 1e-9].any() and valid[t > 91.0].mean() > 0.99


def test_online_init_does_not_start_from_a_stray_ping(dive: Dive) -> None:
    # One ping with ranges at 5 s, then none until 90 s: the swath starts again at 90 s.
    t = dive.samples.t_s - dive.samples.t_s[0]
    ranges = dive.samples.ranges_m.copy()
    stray = int(np.argmin(np.abs(t - 5.0)))
    blank = t < 90.0
    blank[stray] = False
    dive.samples.ranges_m[blank] = np.nan
    try:
        res = run_dive(dive, RunConfig(init="online", cp_per_km=50.0, online_swath_s=30.0))
    finally:
        dive.samples.ranges_m[:] = ranges
    assert res.init_time_s - res.t_s[0] == pytest.approx(120.0, abs=0.5)


def test_result_folder_is_complete_and_atomic(dive: Dive, tmp_path: Path) -> None:
    res = run_dive(dive, RunConfig(init="dem", cp_per_km=50.0))
    out = tmp_path / "result"
    m = write_result(out, dive, res)
    for name in (
        "commands.csv",
        "dvl_commands.csv",
        "dvl_lowpass_commands.csv",
        "bias.csv",
        "map.npz",
        "metrics.json",
        "run.json",
    ):
        assert (out / name).exists(), name
    assert not [p for p in out.iterdir() if p.name.startswith(".")]
    rows = (out / "commands.csv").read_text().splitlines()
    assert len(rows) == len(dive.samples) + 1
    assert rows[0].startswith(
        "t_s,heading_deg,tilt_deg,slope_deg,normal_east,normal_north,normal_up,valid,heading_held"
    )
    assert json.loads((out / "metrics.json").read_text()) == m
    sm = m["smoothness"]
    # The paper's claim on simulated rocky terrain: the spline command is far smoother.
    assert sm["spline"]["p95_change_5s_deg"] < 0.6 * sm["dvl"]["p95_change_5s_deg"]
    assert m["filter"]["projections_not_converged"] == 0
    assert set(m["prediction"]) == {"spline", "spline_surface", "dvl_local", "flat", "spline_survey"}
    assert m["truth"]["map_rms_height_error_m"] < 1.0


def test_dem_init_without_a_dem_is_a_clear_error(dive: Dive) -> None:
    no_dem = Dive(dive.path, dive.meta, dive.samples, None)
    with pytest.raises(PipelineError, match="--init dem needs a DEM"):
        run_dive(no_dem, RunConfig(init="dem"))


def test_interrupted_write_leaves_nothing(tmp_path: Path) -> None:
    target = tmp_path / "out.csv"
    with pytest.raises(RuntimeError), atomic_open(target) as f:
        f.write("half a file")
        raise RuntimeError("interrupted")
    assert list(tmp_path.iterdir()) == []


# The first minute's runs have the whole dive's truth beside them, which the replay says it ignores.
@pytest.mark.filterwarnings("ignore::seaspline.io.truth.TruthWarning")
def test_run_json_records_what_was_asked_and_what_auto_chose(dive: Dive, tmp_path: Path) -> None:
    from seaspline.replay.runner import RunOptions, replay_to_folder

    def run(name: str, opts: RunOptions, rows: int | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
        metrics = replay_to_folder(dive if rows is None else dive.rows(slice(0, rows)), tmp_path / name, opts)
        return json.loads((tmp_path / name / "run.json").read_text()), metrics

    # `seaspline run DIVE --out R`: auto density, no --set (the dive's first two minutes: the
    # bank chooses on them as on the whole).
    asked, metrics = run("default", RunOptions(), rows=600)
    assert asked["config"]["cp_per_km_auto"] is True and asked["config"]["filter_overrides"] == {}
    chose = asked["auto"]
    assert chose["cp_per_km"] == metrics["cp_per_km"] == metrics["cp_per_km_auto"]["cp_per_km"]
    # With a DEM the bank chose the DEM-prior sigma too, and the filter ran with it.
    assert asked["config"]["init"] == "dem" and chose["sigma_z_m"] is not None
    assert chose["sigma_z_m"] == asked["filter"]["sigma_z_m"] == metrics["cp_per_km_auto"]["sigma_z_m"]
    # A user's sigma is recorded as theirs, and auto leaves it alone.
    asked, metrics = run("set", RunOptions(settings=("sigma_z_m=2",)), rows=600)
    assert asked["config"]["filter_overrides"] == {"sigma_z_m": 2.0} and asked["filter"]["sigma_z_m"] == 2.0
    assert asked["auto"]["sigma_z_m"] is None and asked["auto"]["cp_per_km"] == metrics["cp_per_km"]
    # A fixed density: nothing chosen.
    # (The dive's first minute: what run.json records does not depend on the dive's length.)
    asked, _ = run("fixed", RunOptions(cp_per_km=40.0), rows=300)
    assert asked["auto"] is None and asked["config"]["cp_per_km"] == 40.0
    assert asked["config"]["cp_per_km_auto"] is False
    # An infinite setting is recorded as such, not as null (which means "not set").
    asked, _ = run("no-gate", RunOptions(cp_per_km=40.0, settings=("gate_chi2=inf",)), rows=300)
    assert (
        asked["config"]["filter_overrides"] == {"gate_chi2": "inf"} and asked["filter"]["gate_chi2"] == "inf"
    )


def _shifted_dem(dive: Dive, out: Path, shift_en: tuple[float, float], crs: str | None) -> Path:
    """The dive's DEM moved by ``shift_en`` (m), written with ``crs``."""
    from seaspline.io.dem import Dem, read_dem, write_dem

    assert dive.dem_path is not None
    d = read_dem(dive.dem_path)
    write_dem(Dem(d.east_m + shift_en[0], d.north_m + shift_en[1], d.up_m, crs), out)
    return out


def test_a_dem_that_does_not_cover_the_dive_is_named_with_both_crs(
    dive: Dive, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from seaspline.cli import main

    far = _shifted_dem(dive, tmp_path / "far.tif", (1.0e4, 0.0), "EPSG:32610")
    out = tmp_path / "r"
    # Before the check this ran to the end on the DEM's fallback plane (exit 0); the river log
    # with a simulated dive's DEM failed on "box: 10038 x 179027 control points".
    assert main(["run", str(dive.path), "--dem", str(far), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "does not overlap the dive" in err[0] and "EPSG:32610" in err[0] and "CRS none" in err[0], err
    assert not out.exists()


def test_a_dem_over_part_of_the_track_is_accepted(dive: Dive, tmp_path: Path) -> None:
    from seaspline.io.dem import read_dem
    from seaspline.replay.pipeline import check_dem_overlaps

    e = dive.samples.east_m[np.isfinite(dive.samples.east_m)]
    # Shifted east so that only the track's eastern end is on it.
    assert dive.dem_path is not None
    d = read_dem(dive.dem_path)
    shift = float(e.max() - d.east_m.min()) - 1.0
    part = read_dem(_shifted_dem(dive, tmp_path / "part.tif", (shift, 0.0), None))
    check_dem_overlaps(dive, part, tmp_path / "part.tif")  # no error
    away = read_dem(_shifted_dem(dive, tmp_path / "away.tif", (shift + 50.0, 0.0), None))
    with pytest.raises(PipelineError, match="does not overlap"):
        check_dem_overlaps(dive, away, tmp_path / "away.tif")


_JUMP_PROBE = """
import json, resource, sys
cap = int(2.5 * 1024**3)  # a regression fails fast here instead of taking the machine
resource.setrlimit(resource.RLIMIT_AS, (cap, cap))
from seaspline.cli import main
rc = main(["run", sys.argv[1], "--out", sys.argv[2], "--init", "dem"])
hwm = [ln for ln in open("/proc/self/status") if ln.startswith("VmHWM:")]
print(json.dumps({"rc": rc, "peak_rss_mb": float(hwm[0].split()[1]) / 1024.0}))
"""


def test_a_first_fix_400_km_away_restarts_the_map_in_bounded_memory(dive: Dive, tmp_path: Path) -> None:
    # Found by fuzzing: a dive whose first sample is 400 km from the rest grew past 22 GB; then
    # the screen held the whole dive 400 km off. Now the first fix is dropped with the next
    # pings that disagree with it, the map restarts where the navigation is, and the result's
    # surface stays on the track.
    import shutil
    import subprocess
    import sys

    jumped = tmp_path / "dive"
    shutil.copytree(dive.path, jumped)
    # The dive's first two minutes: the jump is at its first sample.
    rows = 600
    lines = (jumped / "samples.csv").read_text().splitlines()[: rows + 1]
    header = lines[0].split(",")
    first = lines[1].split(",")
    for col in ("east_m", "north_m"):
        first[header.index(col)] = repr(float(first[header.index(col)]) + 4.0e5)
    lines[1] = ",".join(first)
    (jumped / "samples.csv").write_text("\n".join(lines) + "\n")
    out = tmp_path / "run"
    done = subprocess.run(
        [sys.executable, "-c", _JUMP_PROBE, str(jumped), str(out)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    probe = json.loads(done.stdout.strip().splitlines()[-1])
    assert probe["rc"] == 0 and probe["peak_rss_mb"] < 1000.0, probe
    metrics = json.loads((out / "metrics.json").read_text())
    detected = metrics["faults"]["detected"]
    assert detected["nav_reset"]["count"] == 1 and detected["nav_implausible"]["count"] == 4
    cp = np.load(out / "map.npz")["control_points"]
    e, n = dive.samples.east_m[:rows], dive.samples.north_m[:rows]
    assert cp[..., 0].max() - cp[..., 0].min() < 2.0 * (np.ptp(e) + 500.0)
    assert cp[..., 1].max() - cp[..., 1].min() < 2.0 * (np.ptp(n) + 500.0)
    assert metrics["filter"]["commands_valid"] > 0.9 * len(e)


@pytest.mark.filterwarnings("ignore::seaspline.cli.run_warnings.DegradedRunWarning")  # a short online run
def test_as_recorded_replays_with_the_settings_dive_json_holds(dive: Dive, tmp_path: Path) -> None:
    import dataclasses
    import shutil

    from seaspline.cli import main
    from seaspline.io.dive import read_meta, write_meta
    from seaspline.replay.config import RunConfig

    rec = tmp_path / "rec"
    shutil.copytree(dive.path, rec)
    # Without recorded settings: one line, before any work.
    assert main(["run", str(rec), "--out", str(tmp_path / "r0"), "--as-recorded"]) == 2
    assert not (tmp_path / "r0").exists()
    step_cfg = RunConfig(init="online", cp_per_km=80.0, relief_memory=False)
    meta = read_meta(rec / "dive.json")
    write_meta(
        rec / "dive.json",
        dataclasses.replace(meta, extra={"recorded_with": {"run": dataclasses.asdict(step_cfg)}}),
    )
    assert main(["run", str(rec), "--out", str(tmp_path / "r1"), "--as-recorded"]) == 0
    asked = json.loads((tmp_path / "r1" / "run.json").read_text())["config"]
    assert asked["init"] == "online" and asked["cp_per_km"] == 80.0 and asked["cp_per_km_auto"] is False
    assert asked["relief_memory"] is False
    # A DEM session: the recording names the DEM its step started from, and the replay uses it.
    assert dive.dem_path is not None
    dem_copy = tmp_path / "elsewhere.tif"
    shutil.copyfile(dive.dem_path, dem_copy)
    (rec / dive.dem_path.name).unlink()  # a recording holds no DEM of its own
    dem_cfg = RunConfig(init="dem", cp_per_km=50.0, relief_memory=False)
    recorded = {"recorded_with": {"run": dataclasses.asdict(dem_cfg), "dem": str(dem_copy)}}
    write_meta(rec / "dive.json", dataclasses.replace(meta, extra=recorded))
    assert main(["run", str(rec), "--out", str(tmp_path / "r2"), "--as-recorded"]) == 0
    run_json = json.loads((tmp_path / "r2" / "run.json").read_text())
    assert run_json["dem"] == str(dem_copy.resolve()) and run_json["config"]["init"] == "dem"
