"""The unbounded map against the dense filter where both fit (5-minute dives on both built-in
sites, hold-out seed 2, both initialisations): at the same knot spacing the median
perpendicularity agrees within 0.1 deg and the map's RMS height error within 10%. (10-minute
dives until 2026-12-25; the 5-minute ones pass the same bounds in 44 s instead of 67 s.)"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest

from seaspline.choices import Init
from seaspline.cli import main
from seaspline.io.dive import read_dive
from seaspline.replay.config import RunConfig
from seaspline.replay.maps import MapKind
from seaspline.replay.pipeline import run_dive
from seaspline.replay.results import write_result
from seaspline.sim.sites import get_site

pytestmark = pytest.mark.slow


def dense_spacing_cp_per_km(extent_m: float, cp_per_km: float) -> float:
    """The control-point density the dense filter really has over ``extent_m``: its clamped knots
    spread n = ceil(extent cp/km / 1000) points over the box, a spacing of extent / (n - 3)."""
    n = math.ceil(extent_m * cp_per_km / 1000.0)
    return 1000.0 / (extent_m / (n - 3))


def replay(dive: Path, init: Init, kind: MapKind, cp_per_km: float, out: Path) -> dict[str, Any]:
    d = read_dive(dive)
    return write_result(out, d, run_dive(d, RunConfig(init=init, cp_per_km=cp_per_km, map=kind)))


def _perp(m: dict[str, Any]) -> float:
    return float(m["truth"]["perpendicularity_deg"]["within_2m"]["spline"]["median"])


@pytest.mark.parametrize("site", ["soquel-4", "clam-field-south"])
def test_windowed_and_dense_agree_where_both_fit(site: str, tmp_path: Path) -> None:
    s = get_site(site)
    dive = tmp_path / "dive"
    assert main(["simulate", "--site", site, "--seed", "2", "--duration-s", "300", "--out", str(dive)]) == 0
    extent = s.extent_m[2] - s.extent_m[0]
    for init in ("dem", "online"):
        dense = replay(dive, init, "dense", s.cp_per_km, tmp_path / f"d_{init}")
        windowed = replay(
            dive, init, "unbounded", dense_spacing_cp_per_km(extent, s.cp_per_km), tmp_path / f"u_{init}"
        )
        for m in (dense, windowed):
            assert m["filter"]["commands_off_map"] == 0
        perp = [
            m["truth"]["perpendicularity_deg"]["within_2m"]["spline"]["median"] for m in (dense, windowed)
        ]
        rms = [m["truth"]["map_rms_height_error_m"] for m in (dense, windowed)]
        assert abs(perp[1] - perp[0]) < 0.1, (site, init, perp)
        assert rms[1] < 1.1 * rms[0], (site, init, rms)
