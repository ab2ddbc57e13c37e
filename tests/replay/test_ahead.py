"""The command ahead (:mod:`seaspline.replay.ahead`): the point 2 s ahead from the track's own
velocity, the map's normal there against a plane's and a bump's analytic normals, and the
metric against the simulated truth beside holding the present command."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from seaspline._core import SplineSurface
from seaspline.io.dive import read_dive
from seaspline.replay.ahead import AHEAD_S, NO_AHEAD, LookAhead
from seaspline.replay.config import RunConfig
from seaspline.replay.pipeline import run_dive
from seaspline.replay.results import write_result
from seaspline.sim.dive import SimConfig, simulate_dive

GRID = np.arange(-50.0, 50.01, 1.0)


def _surface(up: np.ndarray) -> SplineSurface:
    # 4 m knots: the bump (10 m wide) is held to a tenth of a degree.
    return SplineSurface.fit_dem(GRID, GRID, up, 250.0)


def test_the_point_ahead_is_two_seconds_of_the_tracks_velocity() -> None:
    look = LookAhead()
    v = np.array([0.3, -0.1])
    got = []
    for k in range(30):
        t = 0.2 * k
        got.append(look.point(t, np.array([1.0 + v[0] * t, 2.0 + v[1] * t, -5.0])))
    # Nothing before half the velocity window; then exactly 2 s of the velocity ahead.
    assert got[0] is None and got[4] is None
    t = 0.2 * 29
    last = got[-1]
    assert last is not None
    np.testing.assert_allclose(
        np.array(last), [1.0 + v[0] * (t + AHEAD_S), 2.0 + v[1] * (t + AHEAD_S)], atol=1e-12
    )
    # Hovering: the point ahead is the point below.
    still = LookAhead()
    for k in range(20):
        p = still.point(0.2 * k, np.array([4.0, 5.0, -3.0]))
    assert p == (4.0, 5.0)
    look.reset()
    assert look.point(10.0, np.array([0.0, 0.0, 0.0])) is None


@pytest.mark.parametrize("shape", ["plane", "bump"])
def test_the_normal_ahead_is_the_surfaces_under_the_point_ahead(shape: str) -> None:
    e, n = np.meshgrid(GRID, GRID)
    if shape == "plane":
        up = -20.0 + 0.2 * e - 0.1 * n

        def true_normal(x: float, y: float) -> np.ndarray:
            return np.asarray(np.array([-0.2, 0.1, 1.0]) / math.sqrt(1.05))
    else:
        up = -20.0 + 3.0 * np.exp(-((e - 8.0) ** 2 + n**2) / 200.0)

        def true_normal(x: float, y: float) -> np.ndarray:
            g = 3.0 * math.exp(-((x - 8.0) ** 2 + y**2) / 200.0)
            gx, gy = g * -(x - 8.0) / 100.0, g * -y / 100.0
            nrm = np.array([-gx, -gy, 1.0])
            return np.asarray(nrm / np.linalg.norm(nrm))

    surface = _surface(up)
    look = LookAhead()
    for k in range(20):
        t = 0.2 * k
        rec = look.normal(surface, t, np.array([0.5 * t, 0.0, -10.0]), 200.0)
    east, north = rec[0], rec[1]
    assert abs(east - 0.5 * (3.8 + AHEAD_S)) < 1e-9 and north == 0.0
    angle = math.degrees(math.acos(min(1.0, float(np.dot(rec[2:], true_normal(east, north))))))
    assert angle < 0.2, angle
    # Off the map: the point is kept, the normal is NaN.
    far = LookAhead()
    for k in range(20):
        rec = far.normal(surface, 0.2 * k, np.array([500.0, 0.0, -10.0]), 200.0)
    assert rec[0] == 500.0 and all(math.isnan(v) for v in rec[2:])
    assert all(math.isnan(v) for v in NO_AHEAD)


@pytest.mark.slow
def test_a_multibeam_maps_the_ground_ahead_better_than_the_dvl(tmp_path: Path) -> None:
    """On soquel-4 with exact navigation the map's normal 2 s ahead, with a 256-ray multibeam
    beside the DVL, is closer to the true 2 m plane there than the DVL-only map's (measured
    2026-12-25, 120 s, seed 4: 0.82 vs 1.00 deg median; holding the present command 1.01 and
    1.05)."""
    from seaspline.sim.multibeam import MultibeamConfig
    from seaspline.sim.navigation import NavConfig

    quiet = NavConfig(usbl_sigma_m=0.0, usbl_outlier_prob=0.0, velocity_sigma_m_s=0.0)
    base = SimConfig(site="soquel-4", seed=4, duration_s=120.0, nav=quiet)
    medians = {}
    for name, cfg in (
        ("dvl", base),
        ("mb", SimConfig(**{**base.__dict__, "multibeam": MultibeamConfig(256)})),
    ):
        dive = read_dive(simulate_dive(cfg, tmp_path / name))
        m = write_result(tmp_path / f"r-{name}", dive, run_dive(dive, RunConfig(init="dem", cp_per_km=100.0)))
        ahead = m["truth"]["command_ahead_2s_deg"]
        assert ahead["samples"] > 0.8 * len(dive.samples), ahead
        medians[name] = (ahead["spline"]["median"], ahead["hold"]["median"])
    print(medians)
    assert medians["mb"][0] < medians["dvl"][0], medians
