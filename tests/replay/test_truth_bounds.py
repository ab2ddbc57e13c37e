"""What the truth allows (docs/decisions/18-what-the-truth-allows.md): the lower bound on the
2 m perpendicularity of a command whose heading is the survey-scale one, checked against a
brute-force search over every camera axis in that heading's vertical plane, and the survey
heading's smoothness against a terrain whose uphill direction turns at a known rate."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from seaspline.frames import camera_axis
from seaspline.replay.metrics import angle_deg, survey_scale_bounds


def _unit(v: np.ndarray) -> np.ndarray:
    return np.asarray(v / np.linalg.norm(v, axis=1, keepdims=True))


def test_the_bound_is_the_best_axis_in_the_vertical_plane_of_the_survey_heading() -> None:
    rng = np.random.default_rng(7)
    n = 400
    # Survey-scale normals 5-40 deg from vertical; 2 m normals up to 30 deg from those.
    n10 = _unit(np.column_stack([rng.normal(0, 0.4, n), rng.normal(0, 0.4, n), np.ones(n)]))
    n10 = n10[np.degrees(np.arccos(n10[:, 2])) > 5.0]
    n2 = _unit(n10 + rng.normal(0, 0.25, n10.shape))
    m = len(n10)
    t = np.arange(m, dtype=float)
    out = survey_scale_bounds(SimpleNamespace(t_s=t, screen_t_s=t), t, n2, n10)
    bound = out["bounds_deg"]["at_survey_heading_2m"]
    # Brute force: every tilt from -90 to 270 deg (past the vertical) at the uphill heading.
    heading = np.degrees(np.arctan2(-n10[:, 0], -n10[:, 1])) % 360.0
    tilts = np.linspace(-90.0, 270.0, 7201)
    best = np.full(m, np.inf)
    for tilt in tilts:
        axis = camera_axis(heading, np.full(m, tilt))
        best = np.minimum(best, angle_deg(axis, -n2))
    assert abs(bound["median"] - float(np.median(best))) < 0.05, (bound, np.median(best))
    assert abs(bound["p95"] - float(np.percentile(best, 95))) < 0.05
    between = out["bounds_deg"]["between_2m_and_10m_normals"]
    assert abs(between["median"] - float(np.median(angle_deg(n2, n10)))) < 1e-9


def test_the_survey_heading_turns_as_the_terrain_does() -> None:
    # A 10 deg slope whose uphill bearing turns 2 deg per second: 10 deg in any 5 s window.
    t = np.arange(0.0, 60.0, 0.2)
    bearing = np.radians(30.0 + 2.0 * t)
    slope = np.radians(10.0)
    # Upward normal of a plane rising toward the bearing (east = sin, north = cos).
    n10 = np.column_stack(
        [-np.sin(slope) * np.sin(bearing), -np.sin(slope) * np.cos(bearing), np.full(len(t), np.cos(slope))]
    )
    out = survey_scale_bounds(SimpleNamespace(t_s=t, screen_t_s=t), t, n10, n10)
    h = out["survey_heading_truth"]
    # The 5 s windows end at the first sample at or after t + 5 s: up to one ping (0.2 s, 0.4
    # deg here) longer.
    assert 10.0 - 1e-6 <= h["p95_change_5s_deg"] <= h["max_change_5s_deg"] <= 10.4 + 1e-6, h
    # The 2 m normal is the 10 m one: an axis in the heading's plane meets it exactly.
    assert out["bounds_deg"]["at_survey_heading_2m"]["median"] < 1e-6
