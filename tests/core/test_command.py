"""Orientation command geometry, the DVL-local baseline, the online plane, and the
command's uncertainty against Monte Carlo."""

from __future__ import annotations

import numpy as np
import pytest

import seaspline


def plane(rise_azimuth_deg: float, slope_deg: float, width_m: float = 100.0) -> seaspline.SplineSurface:
    """A plane rising toward compass azimuth ``rise_azimuth_deg`` at ``slope_deg``."""
    az, s = np.radians(rise_azimuth_deg), np.tan(np.radians(slope_deg))
    t = seaspline.clamped_uniform_knots(5, 3)
    g = seaspline.greville_abscissae(t, 3)
    cp = np.zeros((5, 5, 3))
    cp[:, :, 0] = width_m * g[:, None]
    cp[:, :, 1] = width_m * g[None, :]
    cp[:, :, 2] = -40 + s * (np.sin(az) * cp[:, :, 0] + np.cos(az) * cp[:, :, 1])
    return seaspline.SplineSurface(t, t, cp)


@pytest.mark.parametrize("azimuth", [0.0, 45.0, 90.0, 200.0, 359.0])
@pytest.mark.parametrize("slope", [5.0, 20.0, 45.0])
def test_planar_slope_gives_uphill_heading_and_complementary_tilt(azimuth: float, slope: float) -> None:
    f = seaspline.SplineTerrainFilter(plane(azimuth, slope))
    z = f.surface.evaluate([[0.5, 0.5]])[0, 2]
    cmd = f.command([50.0, 50.0, z + 3.0])
    assert cmd.valid and not cmd.heading_held
    assert abs((cmd.heading_deg - azimuth + 180) % 360 - 180) < 1e-9
    assert cmd.tilt_deg == pytest.approx(90.0 - slope, abs=1e-9)
    assert cmd.slope_deg == pytest.approx(slope, abs=1e-9)
    # The camera axis -n points from the vehicle to the terrain below.
    assert cmd.normal[2] > 0


def test_flat_terrain_holds_vehicle_then_previous_heading() -> None:
    f = seaspline.SplineTerrainFilter(plane(0.0, 0.0))
    cmd = f.command([50.0, 50.0, -37.0], vehicle_heading_deg=123.0)
    assert cmd.heading_held and cmd.heading_deg == pytest.approx(123.0)
    assert cmd.tilt_deg == pytest.approx(90.0)
    sloped = seaspline.SplineTerrainFilter(plane(30.0, 10.0))
    z = sloped.surface.evaluate([[0.5, 0.5]])[0, 2]
    assert sloped.command([50.0, 50.0, z + 3.0]).heading_deg == pytest.approx(30.0)
    # A 2 deg slope is below the 3 deg threshold: hold 30, not the vehicle's 270.
    g = seaspline.SplineTerrainFilter(plane(30.0, 2.0))
    g.command([50.0, 50.0, 0.0], vehicle_heading_deg=270.0)
    cmd = g.command([50.0, 50.0, 0.0], vehicle_heading_deg=270.0, min_slope_deg=1.0)
    assert cmd.heading_deg == pytest.approx(30.0) and not cmd.heading_held
    cmd = g.command([50.0, 50.0, 0.0], vehicle_heading_deg=270.0)
    assert cmd.heading_held and cmd.heading_deg == pytest.approx(30.0)


def test_vehicle_beside_the_map_is_flagged() -> None:
    f = seaspline.SplineTerrainFilter(plane(0.0, 10.0))
    cmd = f.command([150.0, 50.0, -20.0])
    assert not cmd.valid and cmd.off_map and np.isnan(cmd.heading_deg)


def beam_dirs(tilt_deg: float = 30.0) -> np.ndarray:
    az = np.radians([45.0, 135.0, 225.0, 315.0])
    t = np.radians(tilt_deg)
    return np.column_stack([np.sin(t) * np.sin(az), np.sin(t) * np.cos(az), -np.full(4, np.cos(t))])


def test_dvl_local_plane_matches_analytic_and_a_wall_gives_zero_tilt() -> None:
    s = plane(120.0, 25.0)
    pos = np.array([50.0, 50.0, s.evaluate([[0.5, 0.5]])[0, 2] + 4.0])
    d = beam_dirs()
    r = s.intersect(np.repeat(pos[None, :], 4, 0), d).range_m
    cmd = seaspline.dvl_local_command(pos, d, r)
    assert cmd.valid
    assert cmd.heading_deg == pytest.approx(120.0, abs=1e-6)
    assert cmd.tilt_deg == pytest.approx(65.0, abs=1e-6)
    # Two beams without bottom lock: fewer than 3 hits, no command.
    assert not seaspline.dvl_local_command(pos, d, [r[0], np.nan, 0.0, r[3]]).valid
    # Hits on a vertical wall x = 10.
    wall = np.array([[10.0, 0.0, 0.0], [10.0, 1.0, 0.0], [10.0, 0.0, 1.0], [10.0, 1.0, 1.0]])
    n, _ = seaspline.fit_plane(wall)
    assert abs(n[2]) < 1e-12
    o = wall - np.array([12.0, 0.5, 0.5])
    cmd = seaspline.dvl_local_command([12.0, 0.5, 0.5], o, np.linalg.norm(o, axis=1))
    assert cmd.tilt_deg == pytest.approx(0.0, abs=1e-9)


def test_online_plane_has_the_given_normal_through_the_point() -> None:
    n = np.array([0.1, -0.2, 1.0])
    n /= np.linalg.norm(n)
    s = seaspline.plane_spline([0, 0, 500, 400], 30.0, n, [250.0, 200.0, -80.0])
    assert s.shape == (15, 12)
    uv = np.random.default_rng(0).uniform(0, 1, (100, 2))
    np.testing.assert_allclose(s.normals(uv), np.broadcast_to(n, (100, 3)), atol=1e-12)
    p = s.project([[250.0, 200.0, -80.0]])
    assert p.distance_m[0] < 1e-9
    with pytest.raises(seaspline.InvalidInputError, match="normal: must point up"):
        seaspline.plane_spline([0, 0, 500, 400], 30.0, [0, 0, -1], [0, 0, 0])


def test_command_sigma_matches_monte_carlo() -> None:
    rng = np.random.default_rng(4)
    s = plane(60.0, 15.0)
    f = seaspline.SplineTerrainFilter(s, sigma_xy_m=0.3, sigma_z_m=1.0, prior_correlation_spacings=1.0)
    d = beam_dirs()
    for k in range(30):
        pos = np.array([30.0 + k, 40.0, -10.0])
        r = s.intersect(np.repeat(pos[None, :], 4, 0), d).range_m
        f.update(pos, d, r + 0.05 * rng.standard_normal(4))
    z = f.surface.evaluate([[0.45, 0.45]])[0, 2]
    cmd = f.command([45.0, 45.0, z + 3.0])
    x, p = f.state(), f.covariance()
    w, q = np.linalg.eigh(p)
    root = q * np.sqrt(np.clip(w, 0, None))
    nu, nv = f.surface.shape
    n_cp = nu * nv
    headings, tilts = [], []
    for _ in range(3000):
        xs = x + root @ rng.standard_normal(len(x))
        cp = (
            np.stack([xs[dd * n_cp : (dd + 1) * n_cp] for dd in range(3)], -1)
            .reshape(nv, nu, 3)
            .transpose(1, 0, 2)
        )
        n = f.surface.with_control_points(cp).normals(cmd.uv[None, :])[0]
        headings.append(np.degrees(np.arctan2(-n[0], -n[1])))
        tilts.append(np.degrees(np.arcsin(n[2])))
    h = np.asarray(headings)
    h_std = np.std((h - cmd.heading_deg + 180) % 360 - 180)
    t_std = np.std(tilts)
    print(f"heading sigma {cmd.heading_sigma_deg:.3f} vs MC {h_std:.3f}")
    print(f"tilt sigma {cmd.tilt_sigma_deg:.3f} vs MC {t_std:.3f}")
    assert cmd.heading_sigma_deg == pytest.approx(h_std, rel=0.1)
    assert cmd.tilt_sigma_deg == pytest.approx(t_std, rel=0.1)


def test_a_heading_the_map_learns_under_the_vehicle_turns_at_the_limit() -> None:
    # Two filters on a plane rising east learn, from the same pings, a floor rising north. The
    # one with max_heading_learning_deg_s = 2 turns at most 2 deg per second of command time
    # while the other steps; once the map settles both face the same way.
    start = plane(90.0, 15.0)
    rate_deg_s = 2.0
    free = seaspline.SplineTerrainFilter(start, sigma_z_m=5.0)
    slow = seaspline.SplineTerrainFilter(start, sigma_z_m=5.0, max_heading_learning_deg_s=rate_deg_s)
    north = plane(0.0, 15.0)
    z = north.evaluate([[0.5, 0.5]])[0, 2]
    vehicle = np.array([50.0, 50.0, z + 5.0])
    dirs = np.array([[0.3, 0.3, -0.9], [-0.3, 0.3, -0.9], [-0.3, -0.3, -0.9], [0.3, -0.3, -0.9]])
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    # Ranges to the north-rising plane: z(y) = z0 + tan(15 deg) (y - 50).
    s = np.tan(np.radians(15.0))
    ranges = (vehicle[2] - z) / (-dirs[:, 2] + s * dirs[:, 1])
    dt_s, last, steps = 0.5, None, []
    for k in range(120):
        t_s = k * dt_s
        for f in (free, slow):
            f.update(vehicle, dirs, ranges)
        c_free = free.command(vehicle, 0.0, 3.0, 0.0, t_s)
        c_slow = slow.command(vehicle, 0.0, 3.0, 0.0, t_s)
        assert c_free.valid and c_slow.valid
        if last is not None:
            step = abs((c_slow.heading_deg - last + 180.0) % 360.0 - 180.0)
            assert step <= rate_deg_s * dt_s + 1e-9, (k, step)
            steps.append(abs((c_free.heading_deg - c_slow.heading_deg + 180.0) % 360.0 - 180.0))
        last = c_slow.heading_deg
    # The free map's heading ran ahead (the limit bit), and the limited one caught up.
    assert max(steps) > 10.0 and steps[-1] < 0.5, (max(steps), steps[-1])
    # And the map did learn the floor rising north (from 90 deg; four beams, one spot).
    assert abs((c_free.heading_deg + 180.0) % 360.0 - 180.0) < 3.0, c_free.heading_deg
