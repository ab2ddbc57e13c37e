"""``seaspline run`` says when a run is degraded: one warning line per problem after the
summary (few valid commands, ``auto`` fell back, a map predicting worse than the DVL plane or
a flat floor, tilts past the vertical, an assumed heading), and ``--dense`` says what it will
build before the work when that is large."""

from __future__ import annotations

import os
import subprocess
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from seaspline.cli import main
from seaspline.cli.run_warnings import (
    MIN_VALID_SHARE,
    TILT_BOUND_DEG,
    TILT_TOLERANCE_DEG,
    DegradedRunWarning,
    assumed_heading,
    auto_fell_back,
    few_valid,
    tilt_past_vertical,
    worse_prediction,
)
from seaspline.io.dive import DiveMeta, read_dive
from seaspline.replay.runner import DENSE_WARN_BYTES, RunOptions, dense_cost

DATA = Path(os.environ.get("SEASPLINE_DATA", Path(__file__).resolve().parents[2].parent / "shared" / "data"))
A50_BAG = DATA / "waterlinked" / "dvl_fast_rectangle.bag"
RIVER = DATA / "pd0" / "winriver02_transect.PD0"


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "seaspline.cli", *args], capture_output=True, text=True, check=False, cwd=cwd
    )


def _simulate(dive: Path) -> None:
    assert main(["simulate", "--site", "clam-field-south", "--out", str(dive), "--duration-s", "10"]) == 0


def _warnings(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if line.startswith("seaspline run: warning: ")]


def test_few_valid_commands_is_a_share_of_the_samples() -> None:
    n = 400
    below = {"filter": {"commands_valid": int(MIN_VALID_SHARE * n) - 1}, "samples": n, "init_time_s": 30.0}
    at = {"filter": {"commands_valid": int(MIN_VALID_SHARE * n)}, "samples": n, "init_time_s": 30.0}
    line = few_valid(below)
    assert line is not None and f"of {n} samples" in line and "30.0 s" in line
    assert few_valid(at) is None


def test_auto_fell_back_names_the_density_and_the_reason() -> None:
    metrics: dict[str, Any] = {"cp_per_km": 140.0, "cp_per_km_auto": {"fallback": "no candidate predicted"}}
    line = auto_fell_back(metrics)
    assert line is not None and "140 cp/km" in line and "no candidate predicted" in line
    assert auto_fell_back({"cp_per_km": 50.0, "cp_per_km_auto": {"fallback": None}}) is None
    assert auto_fell_back({"cp_per_km": 50.0, "cp_per_km_auto": None}) is None


def test_prediction_is_compared_on_the_beams_every_predictor_predicted(rng: np.random.Generator) -> None:
    measured = rng.uniform(2.0, 4.0, (200, 4))
    good = measured + rng.normal(0.0, 0.01, measured.shape)
    bad = measured + rng.normal(0.0, 0.3, measured.shape)
    ranges = {"measured_m": measured, "spline_m": good, "dvl_local_m": bad, "flat_m": bad.copy()}
    assert worse_prediction(ranges) is None
    line = worse_prediction({**ranges, "spline_m": bad, "dvl_local_m": good})
    assert line is not None and "the DVL plane" in line and "a flat floor" not in line
    # The map starts late: a flat floor that is good only before the map starts is not
    # counted against it (the beams compared are those all three predicted).
    late = good.copy()
    late[:100] = np.nan
    flat = bad.copy()
    flat[:100] = measured[:100]
    assert worse_prediction({**ranges, "spline_m": late, "flat_m": flat}) is None


def test_tilt_past_the_vertical_warns_when_most_valid_commands_look_back() -> None:
    beyond = TILT_BOUND_DEG + TILT_TOLERANCE_DEG
    tilt = np.array([60.0, beyond - 0.1, beyond + 1.0, beyond + 2.0, 104.0, np.nan])
    cols = {
        "tilt_deg": tilt,
        "valid": np.array([1.0, 1, 1, 1, 1, 0]),
        "heading_held": np.array([0.0, 0, 0, 1, 0, 0]),
    }
    line = tilt_past_vertical(cols)
    assert line is not None and line.startswith("3 of 5 valid commands") and "104.0 deg" in line
    assert "1 of them on a held heading" in line
    # Half or fewer past it (a heading lagging on rough ground) is no warning.
    assert tilt_past_vertical({**cols, "tilt_deg": np.where(tilt > 100.0, 60.0, tilt)}) is None
    assert tilt_past_vertical({**cols, "tilt_deg": np.minimum(tilt, TILT_BOUND_DEG)}) is None


def test_an_assumed_heading_is_named() -> None:
    line = assumed_heading(DiveMeta(site="x", extra={"source": {"assumed_heading_deg": 0.0}}))
    assert line is not None and "0 deg" in line and "relative" in line
    # Dives imported before the key existed say it in their attitude text.
    old = DiveMeta(site="x", extra={"source": {"attitude": "assumed (--assume-heading-deg 0; ...)"}})
    assert assumed_heading(old) is not None
    imu = DiveMeta(site="x", extra={"source": {"attitude": "/imu (sensor_msgs/Imu)"}})
    assert assumed_heading(imu) is None
    assert assumed_heading(DiveMeta(site="x")) is None


@pytest.mark.skipif(not A50_BAG.exists(), reason=f"Water Linked recording not found at {A50_BAG}")
def test_the_a50_bag_without_position_or_heading_warns_of_each_problem(tmp_path: Path) -> None:
    imp = _cli("import", "rosbag", str(A50_BAG), "--out", "a50", "--assume-heading-deg", "0", cwd=tmp_path)
    assert imp.returncode == 0, imp.stderr
    proc = _cli("run", "a50", "--out", "r", cwd=tmp_path)
    assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr
    got = _warnings(proc.stderr)
    assert len(got) == len(proc.stderr.strip().splitlines()), proc.stderr  # each one line
    joined = "\n".join(got)
    for needle in (
        "heading was assumed at import (0 deg",
        "have a valid command",
        "--cp-per-km auto fell back",
        "the map predicts the ranges worse than the DVL plane",
    ):
        assert needle in joined, proc.stderr
    assert "(auto, fell back)" in proc.stdout
    # The survey plane's command faces uphill; the map's, on a held heading, looks back past
    # straight down on most of this bag (73 of 95 commands, 2026-12-24).
    assert "deg past the vertical" not in joined, proc.stderr
    map_cmd = _cli("run", "a50", "--out", "r-map", "--no-survey-plane", cwd=tmp_path)
    assert map_cmd.returncode == 0, map_cmd.stderr
    assert "deg past the vertical" in "\n".join(_warnings(map_cmd.stderr)), map_cmd.stderr


@pytest.mark.skipif(not RIVER.exists(), reason=f"real PD0 log not found at {RIVER}")
def test_the_river_log_does_not_warn_of_what_it_does_well(tmp_path: Path) -> None:
    assert _cli("import", "pd0", str(RIVER), "--out", "river", cwd=tmp_path).returncode == 0
    proc = _cli("run", "river", "--out", "r", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    joined = "\n".join(_warnings(proc.stderr))
    for needle in ("have a valid command", "fell back", "predicts the ranges worse", "assumed"):
        assert needle not in joined, proc.stderr


def test_dense_cost_follows_the_box_and_the_density(tmp_path: Path) -> None:
    _simulate(tmp_path / "d")
    dive = read_dive(tmp_path / "d")
    small = dense_cost(dive, RunOptions(dense=True, cp_per_km=50.0, site_box_m=(0.0, 0.0, 100.0, 100.0)))
    big = dense_cost(dive, RunOptions(dense=True, cp_per_km=50.0, site_box_m=(0.0, 0.0, 400.0, 200.0)))
    assert small.control_points == ((5, 5),) and big.control_points == ((20, 10),)
    for cost in (small, big):
        assert cost.states == tuple(3 * ne * nn + 3 for ne, nn in cost.control_points)
        assert cost.covariance_bytes == sum(8.0 * n * n for n in cost.states)
    # auto: the bank tries every density; the run may hold its two finest levels at once.
    auto = dense_cost(dive, RunOptions(dense=True, cp_per_km="auto", site_box_m=(0.0, 0.0, 400.0, 200.0)))
    assert len(auto.states) == 2 and min(auto.states) > max(big.states)


def test_a_large_dense_box_warns_before_the_work(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    _simulate(tmp_path / "d")
    import seaspline.replay.runner as runner

    class StopError(Exception):
        pass

    seen: list[list[str]] = []

    def no_work(*args: object, **kwargs: object) -> dict[str, Any]:
        seen.append([str(w.message) for w in caught])
        raise StopError

    monkeypatch.setattr(runner, "replay_to_folder", no_work)
    # 100 cp/km over 1 x 1 km: 100 x 100 control points, a 30,003-state filter (7.2 GB).
    big = ["--dense", "--cp-per-km", "100", "--site-box", "0", "0", "1000", "1000"]
    with warnings.catch_warnings(record=True) as caught, pytest.raises(StopError):
        warnings.simplefilter("always")
        main(["run", str(tmp_path / "d"), "--out", str(tmp_path / "r"), *big])
    assert len(seen) == 1 and any("--dense over the 1000 x 1000 m box" in m for m in seen[0]), seen
    assert any(issubclass(w.category, DegradedRunWarning) for w in caught)
    # A small box: no warning.
    small = ["--dense", "--cp-per-km", "50", "--site-box", "0", "0", "100", "100"]
    small_cost = dense_cost(
        read_dive(tmp_path / "d"), RunOptions(dense=True, cp_per_km=50.0, site_box_m=(0.0, 0.0, 100.0, 100.0))
    )
    assert small_cost.covariance_bytes < DENSE_WARN_BYTES
    with warnings.catch_warnings(record=True) as caught, pytest.raises(StopError):
        warnings.simplefilter("always")
        main(["run", str(tmp_path / "d"), "--out", str(tmp_path / "r"), *small])
    assert not any("--dense" in m for m in seen[1]), seen


def test_a_navigation_reset_is_named() -> None:
    from seaspline.cli.run_warnings import navigation_reset

    assert navigation_reset({"faults": {"detected": {"range_spike": {"count": 3}}}}) is None
    detected = {
        "nav_reset": {"count": 1, "first_t_s": 1.0},
        "nav_implausible": {"count": 4},
        "off_dem": {"count": 1},
    }
    line = navigation_reset({"faults": {"detected": detected}})
    assert line is not None and "restarted" in line and "4 far pings" in line and "off the DEM" in line
