"""Dives without USBL (``simulate --nav dvl --route lawnmower``): the dead reckoning's error
grows by its stated drift of the distance run, the lawnmower crosses its own lines, and the
dive says how it was navigated."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from seaspline.io.dive import read_dive
from seaspline.replay.metrics import read_truth_samples
from seaspline.sim.dive import SimConfig, lawnmower_route, simulate_dive
from seaspline.sim.navigation import dead_reckoning


def test_the_dead_reckoning_drifts_by_its_percentage_of_the_distance_run() -> None:
    """Straight at 0.5 m/s for an hour: the error's size at the end over the distance is the
    drift (its direction turns slowly, so a little less), over 20 seeds; zero drift integrates
    the velocity exactly."""
    t = np.arange(0.0, 3600.0, 0.2)
    v = np.column_stack([np.full(len(t), 0.5), np.zeros(len(t))])
    truth = np.column_stack([0.5 * t, np.zeros(len(t))])
    ratios = []
    for seed in range(20):
        en = dead_reckoning(t, v, np.zeros(2), 1.0, np.random.default_rng(seed))
        ratios.append(np.hypot(*(en[-1] - truth[-1])) / (0.5 * t[-1]))
    assert 0.008 < np.median(ratios) <= 0.01, ratios
    exact = dead_reckoning(t, v, np.zeros(2), 0.0, np.random.default_rng(0))
    assert np.allclose(exact, truth, atol=1e-9)
    with pytest.raises(ValueError, match="drift_percent"):
        dead_reckoning(t, v, np.zeros(2), float("nan"), np.random.default_rng(0))


def _segments_cross(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> bool:
    def side(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> float:
        return float((q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]))

    return side(a, b, c) * side(a, b, d) < 0 and side(c, d, a) * side(c, d, b) < 0


def test_the_lawnmower_crosses_its_lines_twelve_times_and_has_the_length_asked() -> None:
    route = np.array(lawnmower_route((125.0, 125.0), 700.0, (0.0, 0.0, 250.0, 250.0)))
    segments = list(itertools.pairwise(route))
    crossings = sum(
        _segments_cross(*segments[i], *segments[j])
        for i in range(len(segments))
        for j in range(i + 2, len(segments))
    )
    assert crossings == 12
    length = float(np.sum(np.hypot(*np.diff(route, axis=0).T)))
    assert abs(length - 700.0) < 1.0, length
    with pytest.raises(ValueError, match="a side of at least"):
        lawnmower_route((10.0, 10.0), 700.0, (0.0, 0.0, 30.0, 30.0))
    with pytest.raises(ValueError, match="a side of at least"):
        lawnmower_route((125.0, 125.0), 100.0, (0.0, 0.0, 250.0, 250.0))


def test_a_lawnmower_too_short_for_the_dive_is_refused_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from seaspline.cli import main

    argv = ["simulate", "--site", "rocky-reef", "--out", str(tmp_path / "d"), "--route", "lawnmower"]
    assert main([*argv, "--duration-s", "60"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--route lawnmower needs --duration-s of at least 613" in err[0], err
    assert not (tmp_path / "d").exists()


def test_a_simulated_dvl_only_dive_says_so_and_drifts(tmp_path: Path) -> None:
    cfg = SimConfig(
        site="rocky-reef", duration_s=700.0, navigation="dvl", nav_drift_percent=2.0, route="lawnmower"
    )
    out = simulate_dive(cfg, tmp_path / "dive")
    dive = read_dive(out)
    assert dive.meta.navigation == "dead_reckoned"
    assert dive.meta.navigation_drift_percent == 2.0
    truth = read_truth_samples(out / "truth")
    err = np.hypot(dive.samples.east_m - truth["east_m"], dive.samples.north_m - truth["north_m"])
    run_m = float(np.sum(np.hypot(np.diff(truth["east_m"]), np.diff(truth["north_m"]))))
    # The start fix's 0.5 m sigma plus up to the drift of the distance run.
    assert err[-1] <= 0.02 * run_m + 2.0, (err[-1], run_m)
    assert err[-1] - err[0] > 0.005 * run_m, (err[0], err[-1], run_m)
