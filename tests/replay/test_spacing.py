"""``--cp-per-km auto`` (docs/decisions/13-survey-scale-choice.md, its "Two-level map"): the bank's
one-ping-ahead pick (the prediction level) must choose finer knots where the terrain has
relief at the knot scale (the rocky reef) than where it is smooth with sparse boulders (the
sediment plain), the same way on other seeds of the same site; its survey-scale pick (the
command level) must give a command closer to the survey-scale terrain than the one-ping-ahead
pick would; and the choice and its evidence go into metrics.json."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from seaspline.errors import SettingsError
from seaspline.io.dive import Dive, read_dive
from seaspline.replay.config import RunConfig
from seaspline.replay.pipeline import run_dive
from seaspline.replay.results import write_result
from seaspline.replay.runner import RunOptions, run_config
from seaspline.replay.screen import RecordingScreen, ReplayedScreen
from seaspline.replay.spacing import CANDIDATES_CP_PER_KM, CANDIDATES_SIGMA_Z_M, bottom_window, choose_spacing
from seaspline.sim.dive import SimConfig, simulate_dive


def _clam(tmp: Path, duration_s: float) -> Dive:
    cfg = SimConfig(site="clam-field-south", seed=3, duration_s=duration_s)
    return read_dive(simulate_dive(cfg, tmp / "d"))


def _next_ping_choice(site: str, seed: int, tmp: Path) -> float:
    dive = read_dive(simulate_dive(SimConfig(site=site, seed=seed, duration_s=200.0), tmp / f"{site}-{seed}"))
    picked = choose_spacing(dive, RunConfig(init="dem"), run_dive)
    return picked.candidates_cp_per_km[picked.next_ping_pick]


@pytest.mark.slow
def test_auto_picks_finer_knots_on_the_reef_than_on_the_plain_and_alike_over_seeds(tmp_path: Path) -> None:
    reef = [_next_ping_choice("rocky-reef", seed, tmp_path) for seed in (1, 2)]
    plain = [_next_ping_choice("sediment-plain", seed, tmp_path) for seed in (1, 2)]
    assert min(reef) > max(plain), (reef, plain)
    # Stable: the seeds of one site land at most one candidate apart.
    for picks in (reef, plain):
        steps = [CANDIDATES_CP_PER_KM.index(p) for p in picks]
        assert max(steps) - min(steps) <= 1, picks


def test_the_choice_and_its_evidence_go_into_the_metrics(tmp_path: Path) -> None:
    dive = _clam(tmp_path, 120.0)
    cfg = run_config(dive, RunOptions(cp_per_km="auto"))
    assert cfg.cp_per_km_auto
    result = run_dive(dive, cfg)
    metrics = write_result(tmp_path / "r", dive, result)
    auto = metrics["cp_per_km_auto"]
    assert metrics["cp_per_km"] == auto["cp_per_km"] == result.config.cp_per_km
    assert auto["fallback"] is None
    # Every density with every DEM sigma.
    pairs = list(zip(auto["candidates_cp_per_km"], auto["candidates_sigma_z_m"], strict=True))
    assert pairs == [(c, z) for c in CANDIDATES_CP_PER_KM for z in CANDIDATES_SIGMA_Z_M]
    assert result.filter.sigma_z_m == auto["sigma_z_m"] == metrics["levels"]["command"]["sigma_z_m"]
    errors = auto["median_abs_error_m"]
    best = min(errors)
    i = pairs.index((auto["cp_per_km"], auto["sigma_z_m"]))
    # The most parsimonious within the tolerance: every candidate before it in (density,
    # sigma) order is outside it.
    limit = best + max(auto["tolerance"] * best, auto["noise_floor_m"])
    before = [e for (c, z), e in zip(pairs, errors, strict=True) if (c, z) < pairs[i]]
    assert errors[i] <= limit and all(e > limit for e in before), auto
    assert all(n > 0 for n in auto["beams"])
    # The prediction level: there exactly when the one-ping-ahead pick is finer.
    fine = auto["candidates_cp_per_km"][auto["next_ping_pick"]]
    level = metrics["levels"]["prediction"]
    assert (level is not None) == (fine > auto["cp_per_km"]), (level, fine)


@pytest.mark.slow
def test_the_survey_scale_pick_commands_closer_to_the_survey_scale_terrain(tmp_path: Path) -> None:
    # On the reef the one-ping-ahead score wants the finest, loosest map (it bends to the
    # rocks the last pings saw); the survey-scale score a coarse one tied to the DEM. Over a
    # 20-minute dive the command of the survey-scale pick must be the closer one to the 10 m
    # terrain normal, and turn less (docs/decisions/13-survey-scale-choice.md). The map's own
    # command, then: with a DEM the default command is the survey-scale plane, whose normal does
    # not depend on the map's density (docs/decisions/16-survey-scale-plane-update.md).
    reef = SimConfig(site="rocky-reef", seed=1, duration_s=1200.0)
    dive = read_dive(simulate_dive(reef, tmp_path / "reef"))
    picked = choose_spacing(dive, RunConfig(init="dem"), run_dive)
    j = picked.next_ping_pick
    assert picked.candidates_cp_per_km[j] > picked.cp_per_km, picked
    ten_m, turn = {}, {}
    for name, cp, sigma_z in (
        ("survey", picked.cp_per_km, picked.sigma_z_m),
        ("next_ping", picked.candidates_cp_per_km[j], picked.candidates_sigma_z_m[j]),
    ):
        cfg = RunConfig(
            init="dem",
            cp_per_km=cp,
            filter_overrides={"sigma_z_m": sigma_z},
            footprint_blend=False,
            survey_plane=False,
        )
        metrics = write_result(tmp_path / name, dive, run_dive(dive, cfg))
        ten_m[name] = metrics["truth"]["perpendicularity_deg"]["within_10m"]["spline"]["median"]
        turn[name] = metrics["smoothness"]["spline"]["p95_change_5s_deg"]
    # Measured 2026-12-24 (seed 1): 10 m 2.16 vs 4.31 deg, p95 turn 0.39 vs 4.59 deg per 5 s.
    assert ten_m["survey"] < 0.75 * ten_m["next_ping"], ten_m
    assert turn["survey"] < 0.5 * turn["next_ping"], turn


def test_without_track_to_score_the_bank_falls_back_and_says_so(tmp_path: Path) -> None:
    # 8 s of dive: the vehicle moves less than the 10 m the survey-scale prediction needs.
    dive = _clam(tmp_path, 8.0)
    picked = choose_spacing(dive, RunConfig(init="dem", cp_per_km=30.0), run_dive)
    assert picked.fallback is not None and "10 m" in picked.fallback
    assert all(n == 0 for n in picked.beams)


def test_a_spacing_that_is_neither_a_number_nor_auto_is_refused(tmp_path: Path) -> None:
    dive = _clam(tmp_path, 20.0)
    with pytest.raises(SettingsError, match="cp-per-km"):
        run_config(dive, RunOptions(cp_per_km="fine"))


def test_with_a_stored_map_only_the_dem_sigma_is_chosen(tmp_path: Path) -> None:
    # A stored map fixes the lattice: the bank must not report a density the map does not have.
    dive = _clam(tmp_path, 60.0)
    first = write_result(tmp_path / "first", dive, run_dive(dive, RunConfig(init="dem", cp_per_km=70.0)))
    assert first["cp_per_km"] == 70.0
    cfg = run_config(dive, RunOptions(cp_per_km="auto", prior_map=str(tmp_path / "first" / "map.zarr")))
    metrics = write_result(tmp_path / "second", dive, run_dive(dive, cfg))
    auto = metrics["cp_per_km_auto"]
    assert set(auto["candidates_cp_per_km"]) == {70.0}, auto["candidates_cp_per_km"]
    assert metrics["cp_per_km"] == 70.0 and metrics["levels"]["prediction"] is None
    assert auto["sigma_z_m"] in CANDIDATES_SIGMA_Z_M


def test_a_bank_candidate_predicts_as_the_full_step_does(tmp_path: Path) -> None:
    # The bank replays the screen the first candidate recorded and skips the footprint blend
    # and the DVL-local plane; neither may change what the map predicts. Faults make the
    # screen do something: a ping back in time, a NaN heading, a short-range spike.
    dive = _clam(tmp_path, 90.0)
    s = dive.samples
    s.t_s[100] = s.t_s[99] - 0.5
    s.heading_deg[150] = np.nan
    s.ranges_m[200, 1] *= 0.3
    # Fine knots: the unbounded map's window moves during the dive (the command's projection
    # is one of the places it follows the vehicle).
    cfg = RunConfig(init="dem", cp_per_km=140.0)
    full = run_dive(dive, cfg)
    assert full.stats["map_window_moves"] > 0, full.stats
    recording = RecordingScreen(cfg.screen)
    first = run_dive(dive, cfg, screen=recording, score_only=True)
    replayed = run_dive(dive, cfg, screen=ReplayedScreen(recording), score_only=True)
    assert len(recording.tape) == len(s)
    for bank in (first, replayed):
        # A candidate is scored on its surface: the full step's relief memory is not run.
        np.testing.assert_array_equal(bank.records.predicted_range_m, bank.records.surface_predicted_range_m)
        for column in ("surface_predicted_range_m", "survey_predicted_range_m", "bias_m"):
            np.testing.assert_array_equal(
                np.array(getattr(bank.records, column)), np.array(getattr(full.records, column)), column
            )
        assert bank.faults == full.faults
        # Scored only: no footprint blend and no DVL-local prediction were made.
        assert all(fp is None for fp in bank.records.footprint)
        assert np.isnan(np.array(bank.records.dvl_predicted_range_m)).all()
    assert sum(c.valid for c in full.records.spline) > 0.9 * len(s)
    assert full.faults is not None
    detected = full.faults["detected"]
    assert isinstance(detected, dict)
    assert detected.keys() >= {"time_backwards", "pose_nan", "range_spike"}, full.faults


def test_a_dive_that_begins_without_bottom_lock_is_scored_from_its_first_lock(tmp_path: Path) -> None:
    # A log that starts at the surface: 120 s with no range. The bank's window starts at the
    # first lock, so it scores the same pings as the dive with those 120 s cut away.
    dive = _clam(tmp_path, 330.0)
    t = dive.samples.t_s
    first = int(np.searchsorted(t, t[0] + 120.0))
    dive.samples.ranges_m[:first] = np.nan
    picked = choose_spacing(dive, RunConfig(init="online"), run_dive)
    assert picked.fallback is None and min(picked.beams) > 0, picked
    assert picked.window_start_s == pytest.approx(t[first] - t[0])
    cut = choose_spacing(dive.rows(slice(first, None)), RunConfig(init="online"), run_dive)
    assert picked.median_abs_error_m == cut.median_abs_error_m
    assert picked.cp_per_km == cut.cp_per_km and cut.window_start_s == 0.0


def test_the_window_grows_while_the_lock_is_scarce(tmp_path: Path) -> None:
    dive = _clam(tmp_path, 600.0)
    t = dive.samples.t_s - dive.samples.t_s[0]
    # 20 s of lock, then none until 200 s: the nominal 180 s window holds 11 % lock (more
    # than a stray ping's 10 %, so the window starts at 0 s).
    dive.samples.ranges_m[(t >= 20.0) & (t < 200.0)] = np.nan
    head, start_s, _ = bottom_window(dive, 180.0)
    ht = head.samples.t_s - dive.samples.t_s[0]
    lock = (np.isfinite(head.samples.ranges_m).sum(axis=1) >= 3).mean()
    assert start_s == 0.0 and 180.0 < ht[-1] <= 4 * 180.0 and lock >= 0.5, (ht[-1], lock)
    # Where the lock is not scarce, the window is the nominal one.
    head, _, _ = bottom_window(_clam(tmp_path / "full", 300.0), 180.0)
    assert head.samples.t_s[-1] - head.samples.t_s[0] == pytest.approx(180.0, abs=0.3)


def test_a_stray_lock_does_not_start_the_window(tmp_path: Path) -> None:
    # One ping with ranges at the surface, then 100 s without: the window starts at the real
    # lock, not at the stray ping (which would have grown the window to its limit short of it).
    dive = _clam(tmp_path, 200.0)
    t = dive.samples.t_s - dive.samples.t_s[0]
    dive.samples.ranges_m[(t > 0.5) & (t < 100.0)] = np.nan
    head, start_s, _ = bottom_window(dive, 25.0)
    assert start_s == pytest.approx(100.0, abs=0.25), start_s
    assert (np.isfinite(head.samples.ranges_m).sum(axis=1) >= 3).mean() > 0.9
