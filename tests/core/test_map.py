"""The unbounded map (``SplineTerrainMap``): exact against the dense filter where its window
covers the whole track, following a long track over a truth grid (ranges ray-cast on a
height grid, not on a spline), exact save -> load -> continue, and clear errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from numpy.typing import NDArray

import seaspline
from seaspline.errors import MapStoreError
from seaspline.frames import beam_directions_world, beam_vectors_body
from seaspline.io.map_store import load_map, read_map_snapshot, save_map
from seaspline.settings import FilterSettings

F64 = NDArray[np.float64]
BODY = beam_vectors_body([45.0, 135.0, 225.0, 315.0], [30.0] * 4)


def truth_grid(e0: float, e1: float, n0: float, n1: float, step: float = 0.5) -> seaspline.HeightGrid:
    east = np.arange(e0, e1 + step / 2, step)
    north = np.arange(n0, n1 + step / 2, step)
    up = (
        -40.0
        + 0.06 * east[None, :]
        - 0.04 * north[:, None]
        + 1.2 * np.sin(east[None, :] / 21.0) * np.cos(north[:, None] / 27.0)
    )
    return seaspline.HeightGrid(east, north, up)


def pings(grid: seaspline.HeightGrid, en: F64, heading_deg: F64, altitude_m: float) -> tuple[F64, F64, F64]:
    """Vehicle positions (n, 3), beam directions (n, 4, 3) and ray-cast ranges (n, 4)."""
    n = len(en)
    up = grid.height(en) + altitude_m
    pos = np.column_stack([en, up])
    dirs = beam_directions_world(heading_deg, np.zeros(n), np.zeros(n), BODY)
    r = grid.ray_cast(np.repeat(pos, 4, axis=0), dirs.reshape(-1, 3), 200.0).reshape(n, 4)
    rng = np.random.default_rng(3)
    return pos, dirs, r + 0.02 * rng.standard_normal(r.shape)


SETTINGS = FilterSettings(
    sigma_xy_m=0.3, sigma_z_m=2.0, sigma_bias_m=0.5, bias_walk_m_per_sqrt_s=0.001, position_sigma_m=0.2
)


@pytest.mark.parametrize("model", ["normal", "point"])
def test_a_window_covering_the_track_equals_the_dense_filter(model: str) -> None:
    settings = SETTINGS.replace(model=model)
    centre = (2000.0, 3000.0)
    m = seaspline.SplineTerrainMap(
        10.0, (1995.0, 2993.0), 12, settings, plane_point=[2000.0, 3000.0, -40.0], centre_en=centre
    )
    # The dense reference on the same knots and prior: the window's own surface at the start.
    dense = seaspline.SplineTerrainFilter(m.window_surface, settings)
    grid = truth_grid(1900.0, 2100.0, 2900.0, 3100.0)
    t = np.arange(500) * 0.05
    en = np.column_stack([centre[0] + 15.0 * np.cos(t), centre[1] + 12.0 * np.sin(1.3 * t)])
    pos, dirs, ranges = pings(grid, en, np.degrees(t) % 360.0, 4.0)
    for k in range(500):
        for f in (m, dense):
            f.predict(0.2)
        a = m.update(pos[k], dirs[k], ranges[k])
        b = dense.update(pos[k], dirs[k], ranges[k])
        np.testing.assert_array_equal(a.status, b.status)
        ca, cb = m.command(pos[k]), dense.command(pos[k])
        assert ca.valid == cb.valid
        if ca.valid:
            assert abs(ca.heading_deg - cb.heading_deg) < 1e-7
    assert m.map_stats["window_moves"] == 0
    np.testing.assert_allclose(m.state(), dense.state(), rtol=0, atol=1e-9)
    np.testing.assert_allclose(m.covariance(), dense.covariance(), rtol=0, atol=1e-9)
    assert m.stats == dense.stats and m.stats["used"] > 1900


def _track(n: int) -> tuple[F64, F64]:
    """A 2 km line east then back 6 m north of it (0.5 m per ping)."""
    out = np.column_stack([np.arange(n) * 0.5, np.zeros(n)])
    back = np.column_stack([out[::-1, 0], np.full(n, 6.0)])
    heading = np.concatenate([np.full(n, 90.0), np.full(n, 270.0)])
    return np.vstack([out, back]), heading


def test_the_window_follows_a_long_track_and_the_return_reads_the_stored_map() -> None:
    grid = truth_grid(-100.0, 2100.0, -100.0, 100.0)
    en, heading = _track(4000)
    pos, dirs, ranges = pings(grid, en, heading, 5.0)
    m = seaspline.SplineTerrainMap(10.0, (0.0, 0.0), 10, SETTINGS, plane_point=[0.0, 0.0, -40.0])
    # Check points 3 m south of the first leg, between 500 and 1500 m along it.
    ce = np.arange(500.0, 1500.0, 20.0)
    cn = np.full(ce.shape, -3.0)
    truth = grid.height(np.column_stack([ce, cn]))
    valid = 0
    err_left: F64 | None = None
    err_back = np.full(ce.shape, np.nan)
    for k in range(len(en)):
        m.predict(0.2)
        m.update(pos[k], dirs[k], ranges[k])
        valid += m.command(pos[k]).valid
        if k == 3999:
            # The first leg is over: those points left the window long ago (stored in tiles).
            z, sigma = m.height(ce, cn)
            err_left = np.abs(z - truth)
            assert np.all(sigma < 0.5)
        if k >= 4000:
            # On the way back, each check point is read as soon as it is inside the window's
            # domain again: read back from its tile, before the return leg's beams reach it
            # (later updates move it as the dense filter would).
            i0 = m.window_origin[0]
            lattice_i = ce / 10.0
            due = np.isnan(err_back) & (lattice_i >= i0 + 1) & (lattice_i <= i0 + m.window_cp - 2)
            if due.any():
                z, _ = m.height(ce[due], cn[due])
                err_back[due] = np.abs(z - truth[due])
    assert valid == len(en)
    assert m.map_stats["window_moves"] > 50 and m.map_stats["hits_outside_window"] == 0
    assert err_left is not None
    assert np.median(err_left) < 0.15, np.median(err_left)
    # The revisit uses the stored map: no worse than 1.2 times its error when it was left.
    assert np.isfinite(err_back).all()
    assert np.nanmedian(err_back) <= 1.2 * np.median(err_left), (np.nanmedian(err_back), np.median(err_left))


def test_save_load_continue_equals_an_uninterrupted_run(tmp_path: Path) -> None:
    grid = truth_grid(-100.0, 1200.0, -100.0, 100.0)
    en, heading = _track(2000)
    pos, dirs, ranges = pings(grid, en, heading, 5.0)

    def run(m: seaspline.SplineTerrainMap, ks: range) -> list[tuple[float, ...]]:
        out = []
        for k in ks:
            m.predict(0.2)
            rep = m.update(pos[k], dirs[k], ranges[k])
            c = m.command(pos[k])
            out.append((c.heading_deg, c.tilt_deg, *rep.nis))
        return out

    def make() -> seaspline.SplineTerrainMap:
        return seaspline.SplineTerrainMap(8.0, (0.0, 0.0), 9, SETTINGS, plane_point=[0.0, 0.0, -40.0])

    a, b = make(), make()
    run(a, range(1500))
    run(b, range(1500))
    b.save(tmp_path / "map.zarr")  # the method and the module function are one
    c = seaspline.SplineTerrainMap.load(tmp_path / "map.zarr")
    assert a.map_stats["window_moves"] > 5
    ra, rc = run(a, range(1500, 4000)), run(c, range(1500, 4000))
    np.testing.assert_array_equal(np.array(ra), np.array(rc))
    np.testing.assert_array_equal(a.state(), c.state())
    np.testing.assert_array_equal(a.covariance(), c.covariance())
    assert a.stats == c.stats and a.map_stats == c.map_stats


def test_bad_input_is_refused_with_the_value(tmp_path: Path) -> None:
    with pytest.raises(seaspline.InvalidInputError, match="window_cp"):
        seaspline.SplineTerrainMap(10.0, (0.0, 0.0), 5)
    with pytest.raises(seaspline.InvalidInputError, match="spacing_m"):
        seaspline.SplineTerrainMap(-1.0, (0.0, 0.0))
    with pytest.raises(seaspline.InvalidInputError, match="3 heights for 1024"):
        seaspline.SplineTerrainMap(10.0, (0.0, 0.0), prior=lambda e, n: np.zeros(3))

    def broken(e: F64, n: F64) -> F64:
        raise RuntimeError("DEM read failed")

    with pytest.raises(RuntimeError, match="DEM read failed"):
        seaspline.SplineTerrainMap(10.0, (0.0, 0.0), prior=broken)
    (tmp_path / "not-a-map").mkdir()
    with pytest.raises(MapStoreError, match="not-a-map"):
        load_map(tmp_path / "not-a-map")


def test_the_prior_callable_fills_new_tiles_and_height_reads_it() -> None:
    def prior(e: F64, n: F64) -> F64:
        return np.where(e < 500.0, -30.0 + 0.01 * e, np.nan)

    m = seaspline.SplineTerrainMap(10.0, (0.0, 0.0), 8, SETTINGS, prior=prior, plane_point=[0, 0, -55.0])
    z, sigma = m.height([100.0, 200.0], [40.0, -60.0])
    # Away from the window the tiles give the prior (a linear function is reproduced exactly).
    np.testing.assert_allclose(z, [-29.0, -28.0], atol=1e-9)
    np.testing.assert_array_less(sigma, [2.1, 2.1])
    assert np.isnan(m.height([5000.0], [0.0])[0][0])  # no tile there yet
    s = m.surface((400.0, 0.0, 700.0, 50.0))  # creates tiles beyond the prior: the fallback plane
    assert np.isfinite(s.control_points).all()


def test_a_seed_from_an_earlier_dive_gives_its_map_before_the_first_ping(tmp_path: Path) -> None:
    grid = truth_grid(-100.0, 1200.0, -100.0, 100.0)
    en, heading = _track(1500)
    pos, dirs, ranges = pings(grid, en, heading, 5.0)
    first = seaspline.SplineTerrainMap(10.0, (0.0, 0.0), 10, SETTINGS, plane_point=[0.0, 0.0, -40.0])
    for k in range(1500):
        first.predict(0.2)
        first.update(pos[k], dirs[k], ranges[k])
    save_map(first, tmp_path / "dive1.zarr")
    snap = read_map_snapshot(tmp_path / "dive1.zarr")
    b = first.bias
    seeded = seaspline.SplineTerrainMap(
        10.0, (0.0, 0.0), 10, SETTINGS, plane_point=[0.0, 0.0, -40.0], seed=snap
    )
    fresh = seaspline.SplineTerrainMap(10.0, (0.0, 0.0), 10, SETTINGS, plane_point=[0.0, 0.0, -40.0])
    e = np.linspace(20.0, 700.0, 30)
    n = np.zeros(30)
    # Its bias starts at zero: it shows dive 1's world-frame map P, the terrain dive 1 saw
    # moved back by dive 1's bias.
    want = grid.height(np.column_stack([e + b[0], n + b[1]])) - b[2]
    z, sigma = seeded.height(e, n)
    assert np.max(np.abs(z - want)) < 0.2
    assert np.all(sigma < 0.6)
    zf, _ = fresh.height(e[:3], n[:3])
    assert np.min(np.abs(zf - want[:3])) > 1.0  # the fallback plane alone is metres off
    with pytest.raises(seaspline.InvalidInputError, match="lattice"):
        seaspline.SplineTerrainMap(8.0, (0.0, 0.0), 10, SETTINGS, seed=snap)


def test_heights_read_from_another_thread_while_the_map_updates() -> None:
    # The live loop's Foxglove thread reads heights while the loop thread predicts and updates
    # the same map: neither may meet the other's borrow ("Already borrowed"), for short
    # batches and for long ones (spread over the thread pool).
    import threading

    grid = truth_grid(-50.0, 250.0, -50.0, 50.0)
    en, heading = _track(400)
    pos, dirs, ranges = pings(grid, en, heading, 5.0)
    m = seaspline.SplineTerrainMap(10.0, (0.0, 0.0), 10, SETTINGS, plane_point=[0.0, 0.0, -40.0])
    errors: list[BaseException] = []
    done = threading.Event()

    def read() -> None:
        rng = np.random.default_rng(1)
        try:
            while not done.is_set():
                for n in (512, 6000):
                    z, sigma = m.height(rng.uniform(0.0, 200.0, n), rng.uniform(-20.0, 20.0, n))
                    assert z.shape == sigma.shape == (n,)
        except BaseException as exc:  # reported below, in the test's thread
            errors.append(exc)

    reader = threading.Thread(target=read)
    reader.start()
    try:
        for k in range(len(en)):
            m.predict(0.2)
            m.update(pos[k], dirs[k], ranges[k])
    finally:
        done.set()
        reader.join(timeout=60.0)
    assert not errors, errors
