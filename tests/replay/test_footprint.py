"""The footprint blend (seaspline.replay.footprint): its weight follows which predictor
describes the ranges, its tilt is the map's when the map predicts better and the DVL
plane's (in the heading's vertical plane) when the DVL predicts better, and the heading is
never its to change."""

from __future__ import annotations

import math

import numpy as np
import pytest

from seaspline.frames import heading_from_normal
from seaspline.replay.footprint import FootprintBlend


def _normal(slope_deg: float, downhill_azimuth_deg: float) -> np.ndarray:
    s, a = math.radians(slope_deg), math.radians(downhill_azimuth_deg)
    return np.array([math.sin(s) * math.sin(a), math.sin(s) * math.cos(a), math.cos(s)])


def _run(map_err_m: float, dvl_err_m: float, seconds: float = 120.0) -> tuple[float, float, float]:
    rng = np.random.default_rng(1)
    blend = FootprintBlend(tau_s=2.0, error_tau_s=20.0)
    nm = _normal(10.0, 180.0)  # rising to the north: camera faces north, tilt 80 deg
    nd = _normal(25.0, 180.0)  # the footprint is steeper
    heading = float(heading_from_normal(nm[None, :])[0])
    out = None
    for k in range(int(seconds * 5)):
        out = blend.update(
            0.2 * k, nm, heading, nd, map_err_m * rng.standard_normal(4), dvl_err_m * rng.standard_normal(4)
        )
    assert out is not None
    return out.weight, out.tilt_deg, heading


def test_map_predicting_better_keeps_the_map_tilt() -> None:
    w, tilt, heading = _run(0.01, 0.3)
    assert w < 0.01
    assert tilt == pytest.approx(80.0, abs=0.3)
    assert heading == pytest.approx(0.0, abs=1e-9)


def test_dvl_predicting_better_takes_the_footprint_tilt() -> None:
    w, tilt, _ = _run(0.3, 0.01)
    assert w > 0.99
    assert tilt == pytest.approx(65.0, abs=0.5)


def test_equal_errors_meet_half_way() -> None:
    w, tilt, _ = _run(0.1, 0.1, seconds=600.0)
    assert w == pytest.approx(0.5, abs=0.1)
    assert 65.0 < tilt < 80.0


def test_bad_time_constants_are_refused() -> None:
    with pytest.raises(ValueError, match="time constants"):
        FootprintBlend(tau_s=0.0)
