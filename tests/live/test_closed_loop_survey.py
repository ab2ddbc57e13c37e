"""The closed loop behind the real protocols: ``sim-vehicle`` flies ``seaspline survey``'s
vehicle over soquel-4 at 8x real time, taking its heading from the SET_ATTITUDE_TARGETs the
live loop sends over loopback MAVLink and its camera tilt from the gimbal commands; the live
loop maps the Water Linked JSON it serves, from the site's DEM. The captured images must be as
perpendicular as the in-process ``survey --controller spline`` (median incidence at most
0.25 deg above it; same site, seed, duration) and more so than the pilot-only run; the
recording must replay to the live commands. At 8x (74 s; 111 s at 4x), 2026-12-25: 1.242 deg
live, 1.132 in process, 1.371 for the pilot; 750 of 1500 pings commanded."""

from __future__ import annotations

import dataclasses
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from tests.live.loopback import assert_replay_equals_live

from seaspline.closedloop.camera import CameraConfig
from seaspline.closedloop.loop import SurveyConfig, run_survey, site_survey_setup
from seaspline.io.dive import read_dive
from seaspline.live.loop import LiveConfig, LiveLoop
from seaspline.live.sim_vehicle import SimVehicle, free_udp_port
from seaspline.live.sources import DvlSource
from seaspline.replay.config import RunConfig
from seaspline.replay.pipeline import run_dive

SITE, SEED, DURATION_S = "soquel-4", 1, 300.0


@pytest.mark.slow
def test_live_loop_steers_sim_vehicle_as_well_as_the_in_process_spline_survey(tmp_path: Path) -> None:
    cfg = SurveyConfig(seed=SEED, duration_s=DURATION_S)
    udp = free_udp_port()
    sim = SimVehicle(speed=8.0, dvl_port=0, mavlink=f"udpout:127.0.0.1:{udp}")
    out = tmp_path / "simv"
    # The sim writes the site's DEM before it waits for a client; write it here first so the
    # live loop can open it at construction.
    from seaspline.live.sim_site import write_a_priori_dem

    terrain, dem, waypoints = site_survey_setup(SITE, SEED)
    write_a_priori_dem(dem, out / "dem.tif")
    # As `seaspline live` flies: the survey-scale plane with the footprint blend on top.
    run = RunConfig(init="dem", cp_per_km=100.0, footprint_blend=True)
    live = LiveLoop(
        LiveConfig(
            dvl=DvlSource("waterlinked", host="127.0.0.1", port=sim.dvl_port),
            mavlink=f"udpin:127.0.0.1:{udp}",
            command="heading+tilt",
            record=tmp_path / "rec",
            run=run,
            dem=out / "dem.tif",
            step_records=None,  # every ping's command, to compare with the replay
        )
    )
    stop = threading.Event()
    got: dict[str, Any] = {}

    def fly() -> None:
        try:
            got["result"] = sim.run_survey(SITE, cfg, CameraConfig(), out)
        finally:
            stop.set()

    th = threading.Thread(target=fly)
    th.start()
    summary = live.run(stop)
    th.join(timeout=60.0)
    live_m = got["result"]["metrics"]
    images = list((out / "images").glob("*.png"))
    assert (out / "metrics.json").exists() and len(images) == live_m["captured_images"]
    # The live loop commanded most of the dive, by ArduSub's rules.
    assert summary.commands_sent > 0.3 * summary.pings
    assert all(mask & 64 for _, _, mask in sim.received.attitude_targets)
    # The same survey in process: the spline controller, and the pilot alone.
    camera = CameraConfig()
    ref = {}
    for c in ("spline", "pilot"):
        # The in-process spline controller is the live step at the live loop's density.
        run_c = dataclasses.replace(cfg, controller=c, cp_per_km=run.cp_per_km)
        ref[c] = run_survey(run_c, terrain, waypoints, dem, camera=camera)["metrics"]
    live_inc = live_m["incidence_deg_median"]
    print(
        "INCIDENCE",
        live_inc,
        {k: v["incidence_deg_median"] for k, v in ref.items()},
        summary.commands_sent,
        summary.pings,
    )
    # Not worse by more than 0.25 deg. Both fly the live step over the same DEM; the live run
    # adds the A50's beams, the relief memory, the command's rate and slew, the tilt in the
    # commanded heading's plane and the machine's timing (1.215 against 1.061 in process was
    # seen with the other live tests on the second core, 2026-12-25).
    assert live_inc < ref["spline"]["incidence_deg_median"] + 0.25, (live_inc, ref)
    assert live_inc < ref["pilot"]["incidence_deg_median"], (live_inc, ref)
    # The recording replays to the live commands.
    replay = run_dive(read_dive(tmp_path / "rec"), run, dem_path=out / "dem.tif")
    assert summary.step is not None
    assert_replay_equals_live(summary.step.rec.spline, replay.records.spline)


@pytest.mark.slow
def test_sim_vehicle_over_a_projected_dem_places_the_live_map_by_the_ekf_origin(tmp_path: Path) -> None:
    from seaspline.io.dem import write_dem
    from seaspline.sim.terrain import synthetic_bathymetry

    # A 160 m square of synthetic bathymetry in UTM zone 10 (Monterey Bay), 2 m cells.
    e0, n0 = 590_000.0, 4_090_000.0
    dem = synthetic_bathymetry(
        (e0, n0, e0 + 160.0, n0 + 160.0),
        np.random.default_rng(4),
        2.0,
        regional_slope=(-0.15, 0.1),
        crs="EPSG:32610",
    )
    write_dem(dem, tmp_path / "bathy.tif")
    udp = free_udp_port()
    sim = SimVehicle(speed=8.0, dvl_port=0, mavlink=f"udpout:127.0.0.1:{udp}")
    out = tmp_path / "simv"
    stop = threading.Event()
    got: dict[str, Any] = {}
    cfg = SurveyConfig(seed=2, duration_s=120.0)

    def fly() -> None:
        try:
            got["result"] = sim.run_survey("soquel-4", cfg, None, out, terrain_file=tmp_path / "bathy.tif")
        finally:
            stop.set()

    th = threading.Thread(target=fly)
    th.start()
    # The sim writes its a-priori DEM (in the DEM's CRS) before it waits for the DVL client.
    while not (out / "dem.tif").exists():
        time.sleep(0.05)
    live = LiveLoop(
        LiveConfig(
            dvl=DvlSource("waterlinked", host="127.0.0.1", port=sim.dvl_port),
            mavlink=f"udpin:127.0.0.1:{udp}",
            command="heading",
            record=tmp_path / "rec",
            run=RunConfig(init="dem", cp_per_km=100.0),
            dem=out / "dem.tif",
        )
    )
    summary = live.run(stop)
    th.join(timeout=60.0)
    rec = read_dive(tmp_path / "rec")
    assert rec.meta.crs == "EPSG:32610"
    # The recorded positions are the simulated vehicle's, in the DEM's CRS (the EKF origin,
    # GPS_GLOBAL_ORIGIN at the DEM's centre, projected back into it).
    s = got["result"]["series"]
    assert summary.recorded > 0.8 * len(s["t_s"])
    assert e0 < rec.samples.east_m.min() and rec.samples.east_m.max() < e0 + 160.0
    assert n0 < rec.samples.north_m.min() and rec.samples.north_m.max() < n0 + 160.0
    assert summary.commands_sent > 0
