"""Lost bottom lock as it happens on a vehicle (``sim-vehicle``): the tether across the beams
(every beam for seconds), a pitch past the beams' geometry (the outer beams), bubbles (random
beams); the live loop holds its map, stops commanding within its rules, and its commands never
turn faster than the slew limit or than they do with lock."""

from __future__ import annotations

import csv
import threading
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pytest
from tests.live.loopback import loopback_pair

from seaspline.io.dive import read_columns
from seaspline.io.waterlinked import A50_BEAMS
from seaspline.live.sim_vehicle import (
    EPOCH_S,
    MAX_BEAM_ANGLE_DEG,
    SimEvent,
    SimVehicle,
    simulate_for_vehicle,
)

LOSSES = (SimEvent(40.0, "lock_loss", 4.0), SimEvent(70.0, "pitch", 3.0), SimEvent(100.0, "lock_loss", 24.0))


class Flight(NamedTuple):
    sim: SimVehicle
    #: The step's own command per ping (step_commands.csv).
    step: dict[str, np.ndarray]
    #: What was sent: (t_s, heading_deg) of each sent command.
    sent: np.ndarray
    not_sent: dict[str, int]


def _fly(dive: Path, rec: Path, events: tuple[SimEvent, ...], bubbles: float) -> Flight:
    sim, loop = loopback_pair(
        dive, speed=12.0, obey=True, command="heading", record=rec, events=events, step_records=None
    )
    sim.bubbles_per_min = bubbles
    stop = threading.Event()
    th = sim.start(stop)
    summary = loop.run(stop)
    th.join(timeout=30.0)
    with open(rec / "live_commands.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["sent"] == "1"]
    sent = np.array([(float(r["t_s"]) - EPOCH_S, float(r["heading_deg"])) for r in rows])
    step = read_columns(rec / "step_commands.csv")
    step["t_s"] = step["t_s"] - EPOCH_S
    return Flight(sim, step, sent, summary.not_sent)


def _turn_p95_deg(t_s: np.ndarray, heading_deg: np.ndarray, window_s: float = 5.0) -> float:
    """p95 of the heading's change over ``window_s`` (unwrapped, interpolated at 1 Hz)."""
    ok = np.isfinite(heading_deg)
    t, h = t_s[ok], np.degrees(np.unwrap(np.radians(heading_deg[ok])))
    grid = np.arange(t[0], t[-1] - window_s, 1.0)
    a, b = np.interp(grid, t, h), np.interp(grid + window_s, t, h)
    return float(np.percentile(np.abs(b - a), 95))


def _range_deg(t_s: np.ndarray, heading_deg: np.ndarray, a_s: float, b_s: float) -> float:
    w = (t_s > a_s) & (t_s < b_s) & np.isfinite(heading_deg)
    h = np.degrees(np.unwrap(np.radians(heading_deg[w])))
    return float(h.max() - h.min())


@pytest.mark.slow
def test_lost_lock_holds_the_map_and_nothing_turns_faster(tmp_path: Path) -> None:
    dive = simulate_for_vehicle(tmp_path / "sim", "soquel-4", seed=2, duration_s=150.0)
    lost = _fly(dive, tmp_path / "lost", LOSSES, bubbles=4.0)
    locked = _fly(dive, tmp_path / "locked", (), bubbles=0.0)
    sim = lost.sim
    # Each way of losing lock happened: the tether (every beam), the pitch (the outer beams
    # only: 35 deg of pitch puts the forward beams past MAX_BEAM_ANGLE_DEG), the bubbles.
    assert sim.lock_lost["lock_loss"] > 0.8 * (28.0 / 0.2)
    assert sim.lock_lost["beam_angle"] > 0.8 * (3.0 / 0.2)
    assert sim.lock_lost["bubbles"] > 0
    assert 22.5 + 35.0 > MAX_BEAM_ANGLE_DEG > 22.5 and len(A50_BEAMS) == 4
    # The map holds through 24 s without a beam: the step's command moves only as the vehicle
    # moves over the held map (1-5 deg here), where with lock it followed the terrain (12 deg).
    held = _range_deg(lost.step["t_s"], lost.step["heading_deg"], 101.0, 124.0)
    followed = _range_deg(locked.step["t_s"], locked.step["heading_deg"], 101.0, 124.0)
    print(f"step heading range over the loss: {held:.2f} deg held, {followed:.2f} deg with lock")
    assert held < 0.6 * followed
    # The gate stopped sending for want of beams (rule 4: 2 s on the pings' clock, simulated
    # seconds here at 12x) and sent again once lock was back.
    assert lost.not_sent.get("fewer than 3 valid beams in the last 2 s", 0) > 0, lost.not_sent
    t_sent = lost.sent[:, 0]
    assert not np.any((t_sent > 100.0 + 2.0 + 1.0) & (t_sent < 124.0)) and np.any(t_sent > 125.0)
    # Nothing turns faster: the sent commands within the slew limit, and their p95 turn over
    # 5 s within 1.5x that of the same dive with lock throughout.
    rate = np.abs(np.diff(np.degrees(np.unwrap(np.radians(lost.sent[:, 1]))))) / np.diff(t_sent)
    turn_lost = _turn_p95_deg(t_sent, lost.sent[:, 1])
    turn_locked = _turn_p95_deg(locked.sent[:, 0], locked.sent[:, 1])
    print(
        f"p95 turn per 5 s: {turn_lost:.2f} deg lost, {turn_locked:.2f} locked; "
        f"max rate {rate.max():.2f} deg/s"
    )
    assert rate.max() <= 10.0 + 1e-6
    assert turn_lost <= 1.5 * turn_locked
