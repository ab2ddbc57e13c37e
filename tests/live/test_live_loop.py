"""End to end over loopback: ``sim-vehicle`` serves a simulated soquel-4 dive (Water Linked
JSON on TCP, ArduSub MAVLink on UDP) at 8x real time, the live loop maps it, commands heading
and tilt through the safety gate and records; then the recording replays with
``run_dive`` to the live commands (to 1e-9), and the simulated vehicle has received only
commands by ArduSub's rules."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import numpy as np
import pytest
from tests.live.loopback import assert_replay_equals_live, loopback_pair

from seaspline.cli import main
from seaspline.io.dive import read_columns, read_dive
from seaspline.live.mavlink_out import mavutil
from seaspline.live.sim_vehicle import simulate_for_vehicle
from seaspline.replay.config import RunConfig, run_config_from_dict
from seaspline.replay.pipeline import run_dive


@pytest.mark.slow
def test_sim_vehicle_and_live_loop_over_loopback_replay_to_the_live_commands(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    dive = simulate_for_vehicle(tmp_path / "sim", "soquel-4", seed=3, duration_s=120.0)
    sim, live = loopback_pair(dive, record=tmp_path / "rec", step_records=None)
    stop = threading.Event()
    th = sim.start(stop)
    summary = live.run(stop)
    th.join(timeout=30.0)
    received = sim.received
    assert summary.step is not None and summary.recorded > 0.9 * 600
    # The vehicle got heading targets with the throttle-ignore bit, and camera pitches.
    targets = received.attitude_targets
    assert summary.commands_sent > 100 and len(targets) >= 0.8 * summary.commands_sent
    assert all(mask & 64 for _, _, mask in targets)
    assert received.gimbal_pitch_deg
    assert any("commanding" in s for s in received.status)
    # The raw streams: every DVL line, and a tlog (read by pymavlink) of both directions.
    raw_lines = (tmp_path / "rec" / "raw" / "dvl.jsonl").read_text().splitlines()
    assert len(raw_lines) >= summary.pings and all(json.loads(x)["line"] for x in raw_lines)
    tlog = mavutil.mavlink_connection(str(tmp_path / "rec" / "raw" / "mavlink.tlog"))
    kinds: dict[str, int] = {}
    while (m := tlog.recv_match()) is not None:
        kinds[m.get_type()] = kinds.get(m.get_type(), 0) + 1
    assert kinds.get("SET_ATTITUDE_TARGET", 0) == summary.commands_sent
    assert kinds.get("ATTITUDE", 0) > 0.9 * summary.pings
    # The recording is a dive, and replaying it gives the live commands.
    rec = read_dive(tmp_path / "rec")
    assert len(rec.samples) == summary.recorded
    replay = run_dive(rec, RunConfig(init="online", cp_per_km=100.0))
    assert_replay_equals_live(summary.step.rec.spline, replay.records.spline)
    # The recording audits itself: its step_commands.csv is the replay's commands.csv, with the
    # settings dive.json recorded (no flag to remember), to 1e-9.
    recorded_with = rec.meta.extra["recorded_with"]["run"]
    assert run_config_from_dict(recorded_with) == live.cfg.run
    assert main(["run", str(tmp_path / "rec"), "--out", str(tmp_path / "audit"), "--as-recorded"]) == 0
    assert "audit: commands.csv equals the recording's step_commands.csv" in capsys.readouterr().out
    want = read_columns(tmp_path / "audit" / "commands.csv")
    got = read_columns(tmp_path / "rec" / "step_commands.csv")
    assert list(got) == list(want)
    for name, column in want.items():
        assert got[name].shape == column.shape, name
        np.testing.assert_allclose(got[name], column, rtol=0, atol=1e-9, equal_nan=True, err_msg=name)


@pytest.mark.slow
def test_closed_loop_obeys_and_a_dvl_stop_releases_the_vehicle_to_the_pilot(tmp_path: Path) -> None:
    dive = simulate_for_vehicle(tmp_path / "sim", "soquel-4", seed=3, duration_s=200.0)
    sim, live = loopback_pair(dive, obey=True, command="heading")
    pause_s = 140.0
    sim.pause_dvl_at_s = pause_s
    stop = threading.Event()
    th = sim.start(stop)
    summary = live.run(stop)
    th.join(timeout=30.0)
    targets = sim.received.attitude_targets
    assert summary.commands_sent > 20 and targets
    # Obeyed: while commanded the vehicle's heading left the pilot's.
    log = np.asarray(sim.heading_log)  # (t, heading, pilot)
    off = np.abs((log[:, 1] - log[:, 2] + 180.0) % 360.0 - 180.0)
    commanded = (log[:, 0] > targets[0][0]) & (log[:, 0] < pause_s)
    assert off[commanded].max() > 1.0
    # DVL stopped: the loop commands only on pings, so nothing comes in the 60 s of simulated
    # time the dive goes on without them (judged on the simulator's clock, which slows with
    # the machine as the loop does; a re-sending timer of any rate above 1/50 s would show) ...
    dive_end_s = float(log[-1, 0])
    assert dive_end_s > pause_s + 50.0
    assert max(t for t, _, _ in targets) < pause_s + 10.0
    # ... and ArduSub's 5 s hold runs out: the vehicle is back on the pilot's heading.
    last_target_s = max(t for t, _, _ in targets)
    back = log[:, 0] > last_target_s + 5.0 + off[log[:, 0] <= pause_s].max() / sim.yaw_rate_deg_s + 1.0
    assert back.any() and off[back].max() < 1e-6
