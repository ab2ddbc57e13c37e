"""Real multibeam logs through ``seaspline run``: each ping's rays predicted by the
map before the ping is used, against the previous ping's own swath (``sensors.<id>`` of
metrics.json; docs/results.md "Multibeam beside the DVL")."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from tests.shared_data import recording_or_skip

from seaspline.io.dive import read_dive
from seaspline.io.multibeam import import_multibeam
from seaspline.replay.config import RunConfig
from seaspline.replay.pipeline import run_dive
from seaspline.replay.results import write_result


def _run(file: str, tmp_path: Path, cp_per_km: float) -> dict[str, Any]:
    import_multibeam(recording_or_skip(file), tmp_path / "dive")
    dive = read_dive(tmp_path / "dive")
    # No DVL and no DEM: the map starts online from the multibeam's first swath.
    return write_result(tmp_path / "run", dive, run_dive(dive, RunConfig(init="online", cp_per_km=cp_per_km)))


def test_the_deep_water_gsf_is_predicted_better_by_the_map_than_by_the_last_swath(tmp_path: Path) -> None:
    # An EM302 at 1.5-3.5 km: max_range_m follows the sensor's soundings; 200 m knots.
    m = _run("multibeam/em302_ex1811_0059.gsf", tmp_path, 5.0)
    s = m["sensors"]["mb0"]
    assert s["pings"] == 50 and s["pings_scored"] >= 30, s
    # 5.33 m against 8.37 m seen on 2026-12-25.
    assert s["map_prediction_error_m_median"] < s["swath_prediction_error_m_median"], s


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="measured 2026-12-25: the R2Sonic pings 19 times a second 3.5 cm apart, so the previous "
    "swath predicts to 7.5 mm; the map at 0.5 m knots gets 7.8 mm (10.1 mm at 1 m, 44 mm at 20 m)",
)
def test_the_shallow_xtf_is_predicted_better_by_the_map_than_by_the_last_swath(tmp_path: Path) -> None:
    m = _run("multibeam/r2sonic2026_sfbay_0009.xtf", tmp_path, 2000.0)
    s = m["sensors"]["mb0"]
    assert s["pings"] == 923 and s["pings_scored"] > 300, s
    assert s["map_prediction_error_m_median"] < s["swath_prediction_error_m_median"], s
