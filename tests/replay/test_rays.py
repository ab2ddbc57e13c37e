"""A range sensor's pings in the replay (seaspline.replay.rays): the previous-swath baseline
against brute-force ray intersection."""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq

from seaspline.io.sensors import RaySet


def _ground(x: float) -> float:
    # Varies across track (x) only, so the previous swath carried along track is exact.
    return -10.0 + 0.8 * math.sin(x / 3.0) + 0.1 * x


def _fan(y_m: float, n: int, swath_deg: float = 120.0) -> RaySet:
    origin = np.array([0.3, y_m, 0.0])
    a = np.radians(np.linspace(-swath_deg / 2, swath_deg / 2, n))
    d = np.column_stack([np.sin(a), np.zeros(n), -np.cos(a)])
    ranges = np.array(
        [brentq(lambda t, v=v: origin[2] + t * v[2] - _ground(origin[0] + t * v[0]), 0, 100) for v in d]
    )
    return RaySet(0.0, origin, d, ranges, np.full(n, 0.02), "mb0")


def test_the_previous_swath_predicts_ground_that_does_not_change_along_track() -> None:
    from seaspline.replay.rays import swath_prediction

    prev, cur = _fan(0.0, 400), _fan(0.7, 97, 110.0)
    pred = swath_prediction(prev, cur)
    # Linear interpolation between soundings 3-17 cm apart (nadir to the swath's edge) on a
    # 0.8 m / 3 m sine: h'' dx^2 / 8 < 0.4 mm of height, 1.3 mm of range at the edge's grazing
    # incidence (1.25 mm seen).
    np.testing.assert_allclose(pred, cur.ranges_m, atol=2e-3)
    assert float(np.median(np.abs(pred - cur.ranges_m))) < 2e-4
    # A tilted swath line is found by its principal axis, whichever way the track runs.
    rot = np.array([[0.6, -0.8, 0.0], [0.8, 0.6, 0.0], [0.0, 0.0, 1.0]])
    p2, c2 = (r._replace(origin_m=rot @ r.origin_m, directions=r.directions @ rot.T) for r in (prev, cur))
    np.testing.assert_allclose(swath_prediction(p2, c2), pred, atol=1e-9)


def test_without_two_soundings_or_for_rays_pointing_up_there_is_no_prediction() -> None:
    from seaspline.replay.rays import swath_prediction

    prev, cur = _fan(0.0, 50), _fan(0.5, 9)
    one = prev._replace(ranges_m=np.where(np.arange(50) == 3, prev.ranges_m, np.nan))
    assert np.isnan(swath_prediction(one, cur)).all()
    up = cur._replace(directions=cur.directions * np.array([1.0, 1.0, -1.0]))
    assert np.isnan(swath_prediction(prev, up)).all()


def test_super_rays_are_runs_of_soundings_within_a_cell_on_the_ground() -> None:
    from seaspline.replay.rays import bin_rays

    # A flat floor 10 m down with a 6 m step up beyond x = 4 m (a wall across the swath).
    n = 201
    a = np.radians(np.linspace(-60, 60, n))
    d = np.column_stack([np.sin(a), np.zeros(n), -np.cos(a)])
    floor_t = 10.0 / np.cos(a)
    x_floor = floor_t * d[:, 0]
    step_t = 4.0 / np.cos(a)
    ranges = np.where(x_floor > 4.0, step_t, floor_t)
    rays = RaySet(0.0, np.zeros(3), d, ranges, np.full(n, 0.03), "mb0")
    out = bin_rays(rays, 2.0)
    pts = out.points_m()
    # Every super-ray's point is on the ground: the floor (z -10) or the step's top (z -4),
    # never in between (a horizontal cell across the wall would average the two).
    on_floor, on_top = np.abs(pts[:, 2] + 10.0) < 1e-9, np.abs(pts[:, 2] + 4.0) < 1e-9
    assert np.all(on_floor | on_top), pts
    assert on_floor.any() and on_top.any()
    # Runs of at most 2 m: about one per 2 m of ground, each far fewer than the rays.
    steps = np.linalg.norm(np.diff(rays.points_m(), axis=0), axis=1)
    ground_m = float(np.sum(steps[steps < 2.0]))  # the floor and the top, not the jump
    assert ground_m / 2.0 - 1 <= len(out.ranges_m) <= ground_m / 2.0 + 3, (len(out.ranges_m), ground_m)
    # The mean of m equal variances: sigma / sqrt(m), with the m of each run.
    counts = np.round((0.03 / out.sigma_m) ** 2)
    assert counts.sum() == n
    np.testing.assert_allclose(out.sigma_m, 0.03 / np.sqrt(counts))
    np.testing.assert_allclose(np.linalg.norm(out.directions, axis=1), 1.0)


def test_no_cell_leaves_the_rays_as_they_are() -> None:
    from seaspline.replay.rays import bin_rays

    rays = _fan(0.0, 20)
    assert bin_rays(rays, 0.0) is rays
    empty = bin_rays(rays._replace(ranges_m=np.full(20, np.nan)), 1.0)
    assert len(empty.ranges_m) == 0 and empty.directions.shape == (0, 3)
