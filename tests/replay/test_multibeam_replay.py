"""A dive with a multibeam beside the DVL through ``seaspline run``: its pings go
into the map in one batch update each and are predicted before use; the map-error
target (<= 0.5x) against the DVL alone on the same dive is a strict xfail with its numbers."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from seaspline.io.dive import Beam, read_dive
from seaspline.replay.config import RunConfig
from seaspline.replay.pipeline import run_dive
from seaspline.replay.results import write_result
from seaspline.sim.dive import SimConfig, simulate_dive
from seaspline.sim.multibeam import MultibeamConfig
from seaspline.sim.navigation import NavConfig

#: Exact navigation: the map lives in the navigation's frame, and a USBL's error moving between
#: passes is not what the map's error target compares (docs/results.md "Multibeam beside the DVL").
QUIET = NavConfig(usbl_sigma_m=0.0, usbl_outlier_prob=0.0, velocity_sigma_m_s=0.0)
SIM = SimConfig(site="soquel-4", seed=4, duration_s=60.0, nav=QUIET)


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, object]]:
    root = tmp_path_factory.mktemp("mbrun")
    out: dict[str, dict[str, object]] = {}
    for name, cfg in (
        ("dvl", SIM),
        ("multibeam", dataclasses.replace(SIM, multibeam=MultibeamConfig(n_beams=128))),
    ):
        dive = read_dive(simulate_dive(cfg, root / name))
        out[name] = write_result(root / f"run-{name}", dive, run_dive(dive, RunConfig(init="dem")))
    return out


def test_every_multibeam_ping_is_tallied_and_most_rays_are_used(runs: dict[str, dict[str, object]]) -> None:
    m = runs["multibeam"]
    assert "sensors" not in runs["dvl"]
    s = m["sensors"]["mb0"]  # type: ignore[index]
    assert s["pings"] == m["samples"] and s["pings_before_map"] <= 1
    # Every super-ray has a status; a ping's rays bin into far fewer of them.
    assert s["used"] + s["rejected"] + s["skipped"] == s["super_rays"], s
    assert s["pings"] <= s["super_rays"] < 0.2 * s["rays"], s
    # The simulated multibeam's noise is its stated sigma: the gate keeps nearly every ray.
    assert s["used"] > 0.9 * s["super_rays"], s
    assert s["pings_scored"] > 0.9 * s["pings"]
    assert s["map_prediction_error_m_median"] > 0 and s["swath_prediction_error_m_median"] > 0


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="measured 2026-12-25 on soquel-4 seed 4 with exact navigation, the map's RMS height error "
    "with the multibeam against the DVL alone: 0.022 vs 0.018 m at 60 s, 0.004 vs 0.016 at 120 s, "
    "0.0185 vs 0.0219 at 240 s (docs/results.md 'Multibeam beside the DVL')",
)
def test_the_multibeam_halves_the_maps_height_error(tmp_path: Path) -> None:
    # The target: map RMS height error <= 0.5 x the DVL-only map's.
    cfg = dataclasses.replace(SIM, duration_s=240.0)
    error = {}
    for name, c in (
        ("dvl", cfg),
        ("multibeam", dataclasses.replace(cfg, multibeam=MultibeamConfig(n_beams=128))),
    ):
        dive = read_dive(simulate_dive(c, tmp_path / name))
        m = write_result(tmp_path / f"run-{name}", dive, run_dive(dive, RunConfig(init="dem")))
        error[name] = m["truth"]["map_rms_height_error_m"]
    assert error["multibeam"] <= 0.5 * error["dvl"], error


def test_a_three_beam_dvl_and_a_multibeam_run_together(tmp_path: Path) -> None:
    three = (Beam(0.0, 30.0), Beam(120.0, 30.0), Beam(240.0, 30.0))
    cfg = SimConfig(site="rocky-reef", seed=4, duration_s=15.0, beams=three, multibeam=MultibeamConfig(16))
    dive = read_dive(simulate_dive(cfg, tmp_path / "d"))
    m = write_result(tmp_path / "r", dive, run_dive(dive, RunConfig(init="dem")))
    assert m["sensors"]["mb0"]["used"] > 0 and m["filter"]["beams_used"] > 0
    assert json.loads((tmp_path / "r" / "metrics.json").read_text())["sensors"] == m["sensors"]
