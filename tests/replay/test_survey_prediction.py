"""The survey-scale prediction (docs/decisions/13-survey-scale-choice.md "Two-level map"): each
ping's ranges from the map as it was ``lag_m`` of track earlier, the score of
``--cp-per-km auto``'s command level. Checked against the ray-plane range written out by hand."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from seaspline._core import SplineSurface, plane_spline
from seaspline.replay.predictors import SurveyScalePredictor

BOX = [-100.0, -100.0, 100.0, 100.0]
DOWN = np.array([[0.0, 0.0, -1.0], [0.5, 0.0, -np.sqrt(0.75)]])


def _flat(height_m: float) -> SplineSurface:
    return plane_spline(BOX, 50.0, [0.0, 0.0, 1.0], [0.0, 0.0, height_m])


def _ranges(height_m: float, origin_up_m: float) -> np.ndarray:
    # A ray d from o meets the plane z = h at (h - o_z) / d_z.
    return np.asarray((height_m - origin_up_m) / DOWN[:, 2], dtype=float)


def test_it_predicts_from_the_newest_map_at_least_the_lag_back() -> None:
    pred = SurveyScalePredictor(lag_m=4.0, snapshot_m=1.0)
    vehicle_up_m = 10.0
    seen: dict[float, np.ndarray] = {}
    # The map is a flat floor at z = -x / 10 while the vehicle is at east x: every snapshot
    # differs, so the one used is known from the range.
    for east in np.arange(0.0, 12.0, 0.5):
        pos = np.array([east, 0.0, vehicle_up_m])
        seen[float(east)] = pred.predict(pos, pos, DOWN, 100.0)
        pred.keep(functools.partial(_flat, -east / 10.0))
    for east, r in seen.items():
        if east < 4.0:
            assert np.isnan(r).all(), (east, r)
            continue
        # Snapshots at whole metres; the newest one at least 4 m back.
        used = np.floor(east - 4.0)
        np.testing.assert_allclose(r, _ranges(-used / 10.0, vehicle_up_m), rtol=1e-9, err_msg=str(east))


def test_a_reset_forgets_the_snapshots() -> None:
    pred = SurveyScalePredictor(lag_m=2.0)
    for east in np.arange(0.0, 5.0, 0.5):
        pos = np.array([east, 0.0, 5.0])
        pred.predict(pos, pos, DOWN, 100.0)
        pred.keep(lambda: _flat(0.0))
    pred.reset()
    pos = np.array([5.0, 0.0, 5.0])
    assert np.isnan(pred.predict(pos, pos, DOWN, 100.0)).all()


@pytest.mark.parametrize(("lag_m", "snapshot_m"), [(0.0, 1.0), (10.0, 0.0), (float("nan"), 1.0)])
def test_a_bad_lag_is_refused(lag_m: float, snapshot_m: float) -> None:
    with pytest.raises(ValueError, match="lag_m"):
        SurveyScalePredictor(lag_m, snapshot_m)
