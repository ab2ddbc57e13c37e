"""Camera rendering, phase-correlation tracking and the capture trigger."""

from __future__ import annotations

import numpy as np
import pytest

from seaspline import HeightGrid
from seaspline.closedloop.camera import (
    CameraConfig,
    CaptureTrigger,
    camera_rotation,
    coverage_m2,
    image_offset_px,
)


def flat_grid() -> HeightGrid:
    e = np.arange(0.0, 200.0 + 0.125, 0.25)
    return HeightGrid(e, e, np.full((len(e), len(e)), -50.0))


def test_rendered_frame_looks_down_and_corners_match_the_pinhole_footprint() -> None:
    g = flat_grid()
    img, corners = g.render([100.0, 100.0, -47.0], camera_rotation(0.0, 90.0), 160, 120, 60.0)
    assert img.shape == (120, 160) and np.isfinite(img).all() and img.std() > 0.01
    # Looking straight down from 3 m with a 60 deg horizontal field of view.
    half_w = 3.0 * np.tan(np.radians(30.0)) * (159 / 160)
    width = np.linalg.norm(corners[1] - corners[0])
    assert width == pytest.approx(2 * half_w, rel=0.01)
    assert np.allclose(corners[:, 2], -50.0)


@pytest.mark.parametrize("shift", [(0, 7), (5, -3), (-12, 9)])
def test_phase_correlation_recovers_known_shifts_within_a_pixel(shift: tuple[int, int]) -> None:
    g = flat_grid()
    big, _ = g.render([100.0, 100.0, -47.0], camera_rotation(0.0, 90.0), 240, 200, 80.0)
    dr, dc = shift
    ref = big[40:160, 40:200]
    moved = big[40 + dr : 160 + dr, 40 + dc : 200 + dc]
    est = image_offset_px(ref, moved)
    assert abs(est[0] - dr) < 1.0 and abs(est[1] - dc) < 1.0, est


def test_capture_trigger_fires_at_the_expected_spacing_on_a_straight_flat_run() -> None:
    g = flat_grid()
    cfg = CameraConfig(capture_fraction=0.5)
    trig = CaptureTrigger(cfg)
    alt, speed, dt = 3.0, 0.2, 0.2
    positions = []
    for k in range(int(120 / dt)):
        y = 60.0 + speed * k * dt
        img, _ = g.render(
            [100.0, y, -50.0 + alt], camera_rotation(0.0, 90.0), cfg.width, cfg.height, cfg.hfov_deg
        )
        if trig.offer(img):
            positions.append(y)
    # Along-track footprint (image height) at 3 m: 2 * 3 * tan(vfov / 2); capture every half of it.
    fx = (cfg.width / 2) / np.tan(np.radians(cfg.hfov_deg / 2))
    footprint_h = alt * cfg.height / fx
    expected = cfg.capture_fraction * footprint_h
    spacing = np.diff(positions)
    print(f"{len(positions)} captures, spacing {spacing.mean():.3f} m (expected {expected:.3f} m)")
    assert len(positions) > 10
    assert spacing.mean() == pytest.approx(expected, rel=0.12)


def test_coverage_of_unit_squares() -> None:
    sq = np.array([[0, 1, 0], [1, 1, 0], [1, 0, 0], [0, 0, 0]], dtype=float)
    assert coverage_m2([sq, sq + np.array([0.5, 0.0, 0.0])], cell_m=0.01) == pytest.approx(1.5, rel=0.03)


def test_tilt_for_heading_maximises_alignment_by_brute_force() -> None:
    from seaspline.closedloop.camera import tilt_for_heading_deg
    from seaspline.replay.metrics import angle_deg

    rng = np.random.default_rng(5)
    tilts = np.linspace(0.0, 180.0, 180001)
    for _ in range(20):
        n = rng.normal(size=3) * [0.4, 0.4, 0.0] + [0.0, 0.0, 1.0]
        n /= np.linalg.norm(n)
        heading = float(rng.uniform(0.0, 360.0))
        h, t = np.radians(heading), np.radians(tilts)
        axes = np.column_stack([np.sin(h) * np.cos(t), np.cos(h) * np.cos(t), -np.sin(t)])
        best = tilts[np.argmin(angle_deg(axes, -np.repeat(n[None], len(tilts), 0)))]
        assert abs(tilt_for_heading_deg(n, heading) - best) < 2e-3
    # Facing uphill it is the terrain's elevation angle, 90 deg - slope.
    slope = np.radians(20.0)
    n = np.array([0.0, -np.sin(slope), np.cos(slope)])  # rises to the north
    assert tilt_for_heading_deg(n, 0.0) == pytest.approx(70.0)
