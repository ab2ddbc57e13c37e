"""Data faults through the live loop: ``sim-vehicle`` serves a simulated dive with fish and
multipath (5 % of the ranges cut to 20-70 %), a beam stuck for 60 s and a 20 m navigation jump
for 30 s (the navigation reaches the loop over MAVLink, the ranges as Water Linked JSON). The
live step's input screen finds them as the replay's does: the recording replays to the live
commands (to 1e-9) with the same faults counted."""

from __future__ import annotations

import threading
from pathlib import Path

import pytest
from tests.live.loopback import assert_replay_equals_live, loopback_pair

from seaspline.io.dive import read_dive
from seaspline.live.sim_vehicle import simulate_for_vehicle
from seaspline.reliability.faults import inject
from seaspline.replay.config import RunConfig
from seaspline.replay.pipeline import run_dive


@pytest.mark.slow
def test_faults_served_live_are_screened_as_in_the_replay(tmp_path: Path) -> None:
    clean = simulate_for_vehicle(tmp_path / "sim", "soquel-4", seed=5, duration_s=200.0)
    dive = inject(clean, tmp_path / "faulted", ["outliers_5pct", "stuck_beam_60s", "nav_jump_20m"], seed=2)
    sim, live = loopback_pair(dive, record=tmp_path / "rec", step_records=None)
    stop = threading.Event()
    th = sim.start(stop)
    summary = live.run(stop)
    th.join(timeout=30.0)
    assert summary.step is not None and summary.recorded > 0.9 * 1000
    counts = summary.step.screen.log.counts
    assert counts.get("nav_jump", 0) == 2, counts
    assert counts.get("stuck_beam", 0) >= 1, counts
    # 5 % of 4 beams x 1000 pings cut short: most of them caught.
    assert counts.get("range_spike", 0) > 0.6 * 0.05 * 4 * summary.recorded, counts
    replay = run_dive(read_dive(tmp_path / "rec"), RunConfig(init="online", cp_per_km=100.0))
    assert replay.faults is not None
    detected = replay.faults["detected"]
    assert isinstance(detected, dict)
    assert {k: v["count"] for k, v in detected.items()} == counts
    assert_replay_equals_live(summary.step.rec.spline, replay.records.spline)
