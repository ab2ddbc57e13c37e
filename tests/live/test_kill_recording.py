"""Nothing lost: ``seaspline live --record`` killed with SIGKILL at random moments while
recording leaves a dive folder that ``read_dive`` accepts every time (a cut last row is
dropped with a warning), a valid prefix of what was recorded, with a raw DVL stream of whole
JSON lines and a tlog pymavlink reads, and each restart continues it as the next navigation
segment.

Kills: ``SEASPLINE_KILLS`` (default 10; tests/reliability/kill_harness.py)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from tests.reliability.kill_harness import KillTally, kill_count

from seaspline.io.dive import read_dive
from seaspline.live.mavlink_out import mavutil
from seaspline.live.sim_vehicle import SimVehicle, free_udp_port, simulate_for_vehicle


@pytest.mark.slow
def test_kill_9_at_random_moments_leaves_a_valid_growing_dive(tmp_path: Path) -> None:
    kills = kill_count()
    # At 8x, 60 s of dive per kill outlasts the kills (each takes 3-6 s here).
    dive = simulate_for_vehicle(tmp_path / "sim", "soquel-4", seed=4, duration_s=max(1200.0, 60.0 * kills))
    udp = free_udp_port()
    sim = SimVehicle(dive, speed=8.0, dvl_port=0, mavlink=f"udpout:127.0.0.1:{udp}")
    sim.start(threading.Event(), wait_for_client_s=30.0)
    record = tmp_path / "rec"
    rng = np.random.default_rng(11)
    rows_before, t_before_s = 0, np.zeros(0)
    tally = KillTally("live --record")
    for _ in range(kills):
        samples = record / "samples.csv"
        size_before = samples.stat().st_size if samples.exists() else 0
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "seaspline.cli",
                "live",
                "--dvl",
                f"waterlinked:127.0.0.1:{sim.dvl_port}",
                "--mavlink",
                f"udpin:127.0.0.1:{udp}",
                "--record",
                str(record),
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        # Wait for the first row this run records, then kill at a random moment.
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and not (samples.exists() and samples.stat().st_size > size_before):
            time.sleep(0.05)
        time.sleep(float(rng.uniform(0.0, 2.0)))
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        tally.kills += 1
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            d = read_dive(record)
        # What was there before is kept as it was: the new recording extends it.
        assert len(d.samples) >= rows_before
        np.testing.assert_array_equal(d.samples.t_s[:rows_before], t_before_s)
        assert np.all(np.diff(d.samples.t_s) > 0)
        rows_before, t_before_s = len(d.samples), d.samples.t_s.copy()
        # The raw stream: whole JSON lines but perhaps a cut last one.
        raw = (record / "raw" / "dvl.jsonl").read_text().splitlines()
        for line in raw[:-1]:
            json.loads(line)
        tlog = mavutil.mavlink_connection(str(record / "raw" / "mavlink.tlog"))
        n_msgs = 0
        while tlog.recv_match() is not None:
            n_msgs += 1
        assert n_msgs > 0
        tally.prefix += 1
    sim.close()
    segments = np.unique(d.samples.segment_ids)
    print(tally.line(), f"({rows_before} rows in {len(segments)} segments)")
    assert tally.prefix == kills and rows_before > 50
    assert len(segments) >= min(3, kills)  # restarts continued the recording as new segments


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_sigterm_and_sigint_stop_cleanly_with_a_complete_recording(
    tmp_path: Path, sig: signal.Signals
) -> None:
    dive = simulate_for_vehicle(tmp_path / "sim", "soquel-4", seed=5, duration_s=300.0)
    udp = free_udp_port()
    sim = SimVehicle(dive, speed=8.0, dvl_port=0, mavlink=f"udpout:127.0.0.1:{udp}")
    done = threading.Event()
    sim.start(done, wait_for_client_s=30.0)
    record = tmp_path / "rec"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "seaspline.cli",
            "live",
            "--dvl",
            f"waterlinked:127.0.0.1:{sim.dvl_port}",
            "--mavlink",
            f"udpin:127.0.0.1:{udp}",
            "--command",
            "heading",
            "--record",
            str(record),
            "--no-status",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline and not (record / "samples.csv").exists():
        time.sleep(0.05)
    time.sleep(2.0)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=20)
    sim.close()
    assert proc.returncode == 0, err
    assert out.startswith("live: ") and "recording:" in out and "Traceback" not in err
    # Flushed and closed: the last row is whole, so reading it warns of nothing.
    assert (record / "samples.csv").read_bytes().endswith(b"\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        d = read_dive(record)
    assert len(d.samples) > 10
