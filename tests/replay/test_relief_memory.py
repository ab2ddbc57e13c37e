"""The relief memory (docs/decisions/13-survey-scale-choice.md "Relief memory"): the residual
relief of the last beams, kriged onto the next ping's hits. Checked against ray-plane ranges
written out by hand, against a seafloor ray-cast on a fine grid, on white noise (where it must
fall back to the surface), and on both real PD0 logs (the issue's target: the map's
one-ping-ahead prediction at or below the previous ping's DVL plane), where it must leave every
command as it was."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from tests.shared_data import DATA

from seaspline._core import HeightGrid, SplineSurface, plane_spline
from seaspline.io.dive import Dive, read_dive
from seaspline.replay.pipeline import RunConfig, run_dive
from seaspline.replay.relief import ReliefMemory, surface_normals, vertical_residual_m
from seaspline.replay.results import command_columns
from seaspline.sim import SimConfig, simulate_dive

BOX = [-60.0, -60.0, 60.0, 60.0]
SLOPE_DEG = 30.0
# A Janus DVL's four beams 30 deg off vertical, pitched and rolled a little.
_A = np.radians(30.0)
BEAMS = np.array(
    [
        [np.sin(_A), 0.1, -np.cos(_A)],
        [-np.sin(_A), 0.0, -np.cos(_A)],
        [0.0, np.sin(_A), -np.cos(_A)],
        [0.1, -np.sin(_A), -np.cos(_A)],
    ]
)
BEAMS /= np.linalg.norm(BEAMS, axis=1, keepdims=True)
NORMAL = np.array([np.sin(np.radians(SLOPE_DEG)), 0.0, np.cos(np.radians(SLOPE_DEG))])


def _plane(up_m: float) -> SplineSurface:
    """The seafloor tilted SLOPE_DEG to the east (up = -tan(slope) x + up_m)."""
    return plane_spline(BOX, 50.0, NORMAL, [0.0, 0.0, up_m])


def _plane_ranges(origin: np.ndarray, up_m: float) -> np.ndarray:
    # A ray o + t d meets the plane n . x = n . (0, 0, up) at t = n . ((0, 0, up) - o) / (n . d).
    return np.asarray((NORMAL @ (np.array([0.0, 0.0, up_m]) - origin)) / (BEAMS @ NORMAL))


def _track(
    measured: Callable[[np.ndarray], np.ndarray], surface: SplineSurface, pings: int, step_m: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, ReliefMemory]:
    """A vehicle 8 m above the surface moving north ``step_m`` a ping over a map that is never
    updated: (measured, surface-predicted, memory-predicted) ranges (pings, 4), and the memory."""
    mem = ReliefMemory()
    out = np.full((3, pings, 4), np.nan)
    for i in range(pings):
        origin = np.array([0.0, -20.0 + i * step_m, 8.0])
        origins = np.repeat(origin[None], 4, 0)
        hit = surface.intersect(origins, BEAMS)
        normal = surface_normals(surface, hit.uv)
        out[2, i] = mem.predict(hit.range_m, hit.point, normal, BEAMS)
        out[0, i] = measured(origin)
        out[1, i] = hit.range_m
        mem.score(out[0, i])
        dz = vertical_residual_m(out[0, i], hit.range_m, normal, BEAMS)
        mem.remember(origin + out[0, i, :, None] * BEAMS, dz)
    return out[0], out[1], out[2], mem


def test_a_raised_slope_is_predicted_along_each_beam() -> None:
    # The map is the 30 deg slope; the seafloor is the same slope 0.5 m higher, under a vehicle
    # holding station. A vertical step on a slope moves each beam's range by dz n_z / (n . d),
    # 0.43-0.87 m here, different for every beam: a conversion that ignored the slope (dz / |d_z|,
    # 0.58 m for all) would be off by 0.15-0.29 m on the up- and down-slope beams, a wrong sign by
    # twice the shift. The kriging shrinks
    # the kept residuals a little (a nugget of 0.1 over 8 pings, the measured hits 0.2-0.4 m
    # from the predicted ones): within 5 %.
    meas, surf, pred, mem = _track(lambda o: _plane_ranges(o, 0.5), _plane(0.0), 40, 0.0)
    np.testing.assert_allclose(
        surf, np.repeat(_plane_ranges(np.array([0.0, -20.0, 8.0]), 0.0)[None], 40, 0), atol=1e-6
    )
    late = slice(mem.min_scored + 5, None)
    shift = surf - meas
    assert shift.min() > 0.43 and shift.max() > 0.87
    assert mem.chosen is not None
    assert (np.abs(pred - meas)[late] < 0.05 * shift[late]).all(), np.abs(pred - meas)[-1] / shift[-1]
    # The residual kept is the vertical step itself, on every beam.
    surface = _plane(0.0)
    origins = np.repeat(np.array([[0.0, -20.0, 8.0]]), 4, 0)
    hit = surface.intersect(origins, BEAMS)
    dz = vertical_residual_m(meas[0], hit.range_m, surface_normals(surface, hit.uv), BEAMS)
    np.testing.assert_allclose(dz, 0.5, atol=1e-9)


def median_abs(measured: np.ndarray, pred: list[np.ndarray]) -> float:
    """Median absolute prediction error over every beam with both, m."""
    return float(np.nanmedian(np.abs(measured - np.array(pred))))


def _rough_floor(rng: np.random.Generator) -> HeightGrid:
    """The 30 deg slope with smooth bumps of about 1.5 m and 0.3 m RMS on it, on a 0.1 m grid."""
    east = np.arange(-30.0, 30.0, 0.1)
    north = np.arange(-30.0, 30.0, 0.1)
    ee, nn = np.meshgrid(east, north)
    bumps = np.zeros_like(ee)
    for _ in range(40):
        k = rng.normal(size=2) * 2.0 * np.pi / 3.0
        bumps += np.cos(k[0] * ee + k[1] * nn + rng.uniform(0, 2 * np.pi))
    bumps *= 0.3 / bumps.std()
    return HeightGrid(east, north, -np.tan(np.radians(SLOPE_DEG)) * ee + bumps)


def test_relief_finer_than_the_knots_is_predicted_from_the_last_pings(rng: np.random.Generator) -> None:
    floor = _rough_floor(rng)
    meas, surf, pred, mem = _track(
        lambda o: floor.ray_cast(np.repeat(o[None], 4, 0), BEAMS), _plane(0.0), 150, 0.1
    )
    late = slice(30, None)
    err_surface = np.nanmedian(np.abs(meas - surf)[late])
    err_memory = np.nanmedian(np.abs(meas - pred)[late])
    assert err_surface > 0.1
    assert err_memory < 0.5 * err_surface, (err_memory, err_surface)
    assert mem.chosen is not None


def test_white_noise_falls_back_to_the_surface(rng: np.random.Generator) -> None:
    # Independent range noise is not relief: nothing in the last pings predicts it, and the
    # memory must not do worse than the surface alone.
    meas, surf, pred, _ = _track(
        lambda o: _plane_ranges(o, 0.0) + rng.normal(0.0, 0.1, 4), _plane(0.0), 400, 0.1
    )
    late = slice(20, None)
    err_surface = np.median(np.abs(meas - surf)[late])
    err_memory = np.median(np.abs(meas - pred)[late])
    assert err_memory <= 1.05 * err_surface, (err_memory, err_surface)


def _station(mem: ReliefMemory, origin: np.ndarray, raise_m: float, pings: int) -> None:
    """``pings`` pings from ``origin`` over the slope ``raise_m`` above the map (never updated)."""
    surface = _plane(0.0)
    origins = np.repeat(origin[None], 4, 0)
    for _ in range(pings):
        hit = surface.intersect(origins, BEAMS)
        normal = surface_normals(surface, hit.uv)
        mem.predict(hit.range_m, hit.point, normal, BEAMS)
        measured = _plane_ranges(origin, raise_m)
        mem.score(measured)
        mem.remember(
            origin + measured[:, None] * BEAMS, vertical_residual_m(measured, hit.range_m, normal, BEAMS)
        )


def test_far_from_every_kept_hit_it_is_the_surface() -> None:
    mem = ReliefMemory(min_scored=3)
    _station(mem, np.array([0.0, 0.0, 8.0]), 0.3, 6)
    assert mem.chosen is not None  # a candidate predicts the 0.3 m step better than the surface
    surface = _plane(0.0)
    far = surface.intersect(np.repeat(np.array([[40.0, 40.0, 8.0]]), 4, 0), BEAMS)
    out = mem.predict(far.range_m, far.point, surface_normals(surface, far.uv), BEAMS)
    # 40 m from the nearest kept hit a 4 m Gaussian covariance is exp(-50): the surface's range.
    np.testing.assert_allclose(out, far.range_m, atol=1e-9)
    near = surface.intersect(np.repeat(np.array([[0.0, 0.0, 8.0]]), 4, 0), BEAMS)
    assert (
        mem.predict(near.range_m, near.point, surface_normals(surface, near.uv), BEAMS) < near.range_m - 0.2
    ).all()
    # A missed ray stays missed, and bad arguments are refused.
    miss = mem.predict(np.full(4, np.nan), np.full((4, 3), np.nan), np.full((4, 3), np.nan), BEAMS)
    assert np.isnan(miss).all()
    with pytest.raises(ValueError, match="capacity"):
        ReliefMemory(capacity=0)


def test_warm_up_reset_and_the_ring_of_kept_beams() -> None:
    mem = ReliefMemory(capacity=6, min_scored=4)
    _station(mem, np.array([0.0, 0.0, 8.0]), 0.3, 3)
    assert mem.chosen is None  # 3 scored pings: still the surface alone
    _station(mem, np.array([0.0, 0.0, 8.0]), 0.3, 1)
    assert mem.chosen is not None
    # A second station 40 m along the slope's contour overwrites the ring, oldest first: after
    # two pings (8 beams, 6 kept) only its own residuals (-0.2 m) are left, none near the first.
    _station(mem, np.array([0.0, 40.0, 8.0]), -0.2, 2)
    surface = _plane(0.0)
    old = surface.intersect(np.repeat(np.array([[0.0, 0.0, 8.0]]), 4, 0), BEAMS)
    np.testing.assert_allclose(
        mem.predict(old.range_m, old.point, surface_normals(surface, old.uv), BEAMS), old.range_m, atol=1e-9
    )
    mem.score(np.full(4, np.nan))  # no return on any beam: not scored, no error
    mem.reset()
    assert mem.chosen is None
    new = surface.intersect(np.repeat(np.array([[0.0, 40.0, 8.0]]), 4, 0), BEAMS)
    np.testing.assert_array_equal(
        mem.predict(new.range_m, new.point, surface_normals(surface, new.uv), BEAMS), new.range_m
    )


@pytest.fixture(scope="module")
def sim_dive(tmp_path_factory: pytest.TempPathFactory) -> Dive:
    out = tmp_path_factory.mktemp("relief") / "dive"
    simulate_dive(SimConfig(site="rocky-reef", duration_s=150.0, seed=2), out)
    return read_dive(out)


@pytest.mark.parametrize("fine_cp_per_km", [None, 100.0])
def test_it_predicts_and_changes_nothing_else(sim_dive: Dive, fine_cp_per_km: float | None) -> None:
    # One level, and a two-level map whose finer level predicts: the memory corrects the
    # predicting level, and every command, footprint tilt, NIS, bias and beam status is the same
    # to the bit without it.
    cfg = RunConfig(init="dem", cp_per_km=50.0, fine_cp_per_km=fine_cp_per_km, fine_sigma_z_m=1.0)
    on = run_dive(sim_dive, cfg)
    off = run_dive(sim_dive, dataclasses.replace(cfg, relief_memory=False))
    a = command_columns(on.t_s, on.records.spline)
    b = command_columns(off.t_s, off.records.spline)
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    assert len(on.records.footprint) == len(off.records.footprint)
    for x, y in zip(on.records.footprint, off.records.footprint, strict=True):
        assert (x is None) == (y is None)
        if x is not None and y is not None:
            np.testing.assert_array_equal(x.normal, y.normal)
            assert (x.tilt_deg, x.weight) == (y.tilt_deg, y.weight)
    assert on.records.nis == off.records.nis
    for column in ("bias_m", "beam_status", "surface_predicted_range_m", "noise_scale"):
        np.testing.assert_array_equal(
            getattr(on.records, column), getattr(off.records, column), err_msg=column
        )
    np.testing.assert_array_equal(off.records.predicted_range_m, off.records.surface_predicted_range_m)
    measured = sim_dive.samples.ranges_m

    assert median_abs(measured, on.records.predicted_range_m) < 0.5 * median_abs(
        measured, on.records.surface_predicted_range_m
    )


PD0 = DATA / "pd0"


@pytest.mark.skipif(
    not (PD0 / "RDI_withBT.000").exists(), reason=f"real PD0 logs not found in {PD0} (set SEASPLINE_DATA)"
)
@pytest.mark.parametrize("log", ["winriver02_transect.PD0", "RDI_withBT.000"])
def test_real_logs_map_predicts_the_next_ping_at_least_as_well_as_the_dvl_plane(
    log: str, tmp_path: Path
) -> None:
    from seaspline.io.pd0 import import_pd0
    from seaspline.replay.runner import RunOptions, run_config

    import_pd0(PD0 / log, tmp_path / "dive")
    dive = read_dive(tmp_path / "dive")
    cfg = run_config(dive, RunOptions())
    res = run_dive(dive, cfg)
    measured = dive.samples.ranges_m

    rec = res.records
    # Measured 2026-12-22: river 0.045 vs 0.049 m, Workhorse 0.106 vs 0.124 m.
    ours, dvl_plane = (
        median_abs(measured, rec.predicted_range_m),
        median_abs(measured, rec.dvl_predicted_range_m),
    )
    assert ours <= 0.95 * dvl_plane, (ours, dvl_plane)
    assert median_abs(measured, rec.predicted_range_m) < 0.8 * median_abs(
        measured, rec.surface_predicted_range_m
    )
    # The memory only predicts: without it every command and the filter's figures are the same.
    without = run_dive(dive, dataclasses.replace(cfg, relief_memory=False)).records
    np.testing.assert_array_equal(without.predicted_range_m, rec.surface_predicted_range_m)
    np.testing.assert_array_equal([c.normal for c in without.spline], [c.normal for c in rec.spline])
    np.testing.assert_array_equal(
        [c.heading_deg for c in without.spline], [c.heading_deg for c in rec.spline]
    )
    assert without.nis == rec.nis
