"""frames.heading_from_normal faces uphill: checked on random planes by stepping along the heading
(the plane rises) and against the Rust core's command on the same plane. A 180 deg flip (facing
downhill) passes any test that accepts h and h + 180, so these assert the bearing itself."""

from __future__ import annotations

import numpy as np

import seaspline
from seaspline.frames import camera_axis, heading_from_normal


def test_heading_from_normal_is_the_uphill_bearing(rng: np.random.Generator) -> None:
    grad = rng.uniform(-0.8, 0.8, size=(200, 2))  # d(up)/d(east), d(up)/d(north)
    grad = grad[np.hypot(grad[:, 0], grad[:, 1]) > 0.02]
    normal = np.column_stack([-grad[:, 0], -grad[:, 1], np.ones(len(grad))])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    heading_deg = heading_from_normal(normal)
    # Independently: the compass bearing of the gradient, east = sin, north = cos.
    want = np.degrees(np.arctan2(grad[:, 0], grad[:, 1])) % 360.0
    np.testing.assert_allclose((heading_deg - want + 180.0) % 360.0 - 180.0, 0.0, atol=1e-9)
    # A step of 1 m along the heading climbs the plane by |grad|.
    h = np.radians(heading_deg)
    climb_m = grad[:, 0] * np.sin(h) + grad[:, 1] * np.cos(h)
    np.testing.assert_allclose(climb_m, np.hypot(grad[:, 0], grad[:, 1]), rtol=1e-9)
    # The camera facing that heading, tilted to the slope's complement, looks along -n.
    tilt_deg = np.degrees(np.arcsin(normal[:, 2]))
    np.testing.assert_allclose(camera_axis(heading_deg, tilt_deg), -normal, atol=1e-12)


def test_heading_from_normal_agrees_with_the_core_command() -> None:
    t = seaspline.clamped_uniform_knots(5, 3)
    g = seaspline.greville_abscissae(t, 3)
    for east_slope, north_slope in [(0.3, 0.0), (0.0, -0.2), (-0.25, 0.1), (0.05, 0.4)]:
        cp = np.zeros((5, 5, 3))
        cp[:, :, 0] = 100.0 * g[:, None]
        cp[:, :, 1] = 100.0 * g[None, :]
        cp[:, :, 2] = -40.0 + east_slope * cp[:, :, 0] + north_slope * cp[:, :, 1]
        f = seaspline.SplineTerrainFilter(seaspline.SplineSurface(t, t, cp))
        z = f.surface.evaluate([[0.5, 0.5]])[0, 2]
        cmd = f.command([50.0, 50.0, z + 3.0])
        mine = float(heading_from_normal(np.asarray(cmd.normal)))
        assert abs((mine - cmd.heading_deg + 180.0) % 360.0 - 180.0) < 1e-9
        assert abs((mine - np.degrees(np.arctan2(east_slope, north_slope)) + 180.0) % 360.0 - 180.0) < 1e-9
