"""ArduSub's vertical model against a real BlueROV2 dive (docs/results.md "ArduSub's vertical
model against a real BlueROV2 log"): shared/data/ardusub's Pier 59 dataflash log read by
seaspline.live.dataflash_log, and the SURFTRAK model flown over its seafloor by
seaspline.live.ardusub_log_replay. Skips, saying where it looked, without the log."""

from __future__ import annotations

import numpy as np
import pytest
from tests.shared_data import recording_or_skip

from seaspline.live.ardusub_log_replay import SURFTRAK, fit_params, log_measurements, replay_surftrak
from seaspline.live.ardusub_vertical import VerticalParams
from seaspline.live.dataflash_log import DataflashLog, mode_segments, read_dataflash

LOG = "ardusub/bluerov2_pier59_surftrak_guided_00000029.BIN"
#: 1.5 x the depth RMS measured 2026-12-25 with the shipped (log-fitted) defaults, 4.1 mm.
DEPTH_RMS_BOUND_M = 0.006


@pytest.fixture(scope="module")
def log() -> DataflashLog:
    return read_dataflash(recording_or_skip(LOG))


def _surftrak(log: DataflashLog) -> tuple[float, float]:
    ((_, t0, t1),) = mode_segments(log, SURFTRAK)
    return t0, t1


def test_the_reader_counts_what_the_data_readme_says(log: DataflashLog) -> None:
    assert log.counts["RFND"] == log.rangefinder.t_s.size == 3999
    assert log.counts["MODE"] == log.modes.t_s.size == 6
    assert log.rf_target.t_s.size == 1006 and np.all(log.rf_target.value == 2.0)
    # SURFTRAK -> GUIDED -> ALT_HOLD -> GUIDED -> STABILIZE -> GUIDED; the range all Good, down.
    assert log.modes.mode.tolist() == [21, 4, 2, 4, 0, 4]
    assert np.all(log.rangefinder.status == 4) and np.all(log.rangefinder.orientation == 25)
    r = log.rangefinder.distance_m
    assert (round(float(r.min()), 2), round(float(r.max()), 2)) == (1.72, 2.32)
    assert log.ctun.t_s.size == 1999 and log.pscd is not None and log.psot is not None
    t0, t1 = _surftrak(log)
    assert t0 == pytest.approx(604.714, abs=1e-3) and t1 - t0 == pytest.approx(64.73, abs=0.01)


def test_what_the_vehicle_did_in_surftrak(log: DataflashLog) -> None:
    """The log's own numbers (measured 2026-12-25): PSC_POSZ_P 1.000 (the target velocity less
    the terrain offset's is the position error times it), the velocity 0.9 s behind the target
    velocity, the height 3.3 s behind the seafloor; 0.036 m/s and 0.072 m/s^2 at most, far
    inside the model's assumed 0.5 m/s and 1 m/s^2, which this segment cannot identify."""
    m = log_measurements(log, *_surftrak(log))
    assert m["pos_p_1_s"] == pytest.approx(1.0, abs=0.01)
    assert m["velocity_lag_s"] == pytest.approx(0.9, abs=0.15)
    assert m["seafloor_to_height_lag_s"] == pytest.approx(3.3, abs=0.5)
    assert m["max_speed_m_s"] < 0.1 * VerticalParams().max_speed_up_m_s
    assert m["max_accel_m_s2"] < 0.1 * VerticalParams().max_accel_m_s2
    assert m["rfnd_record_hz"] == pytest.approx(20.0, abs=0.05)


def test_surftrak_model_tracks_the_logged_depth(log: DataflashLog) -> None:
    """Over the SURFTRAK segment the model (shipped defaults) keeps within the bound of the
    vehicle's logged height; the defaults before the fit (1.0 /s, 0.3 s) do not (measured
    28.7 mm), so the bound can fail. The coded parts agree too: the same two target messages
    as the log's, the target the log's DSAlt, the filtered range within 1 cm (measured 4.3 mm)."""
    t0, t1 = _surftrak(log)
    rp = replay_surftrak(log, t0, t1)
    assert rp.readings == 1294
    assert rp.depth_rms_m() < DEPTH_RMS_BOUND_M  # measured 2026-12-25: 4.1 mm (max 9.8 mm)
    assert rp.texts == [text for t, text in log.texts if t0 <= t <= t1]
    has = rp.model_target_m > 0
    assert has.sum() >= has.size - 1 and np.allclose(rp.model_target_m[has], rp.log_target_m[has])
    filt = rp.model_filtered_range_m[has] - rp.log_filtered_range_m[has]
    assert float(np.sqrt(np.mean(filt**2))) < 0.01
    before = replay_surftrak(log, t0, t1, VerticalParams(pos_p_1_s=1.0, velocity_tau_s=0.3))
    assert before.depth_rms_m() > 3 * DEPTH_RMS_BOUND_M  # measured 28.7 mm


def test_the_defaults_are_the_logs_fit(log: DataflashLog) -> None:
    """Fitted afresh from the defaults, the gain and the lag stay near them (measured
    2026-12-25: 0.819 /s, 1.956 s, 3.6 mm) and the RMS gains little (4.1 mm at the defaults)."""
    t0, t1 = _surftrak(log)
    fitted, rms = fit_params(log, t0, t1)
    defaults = VerticalParams()
    assert fitted.pos_p_1_s == pytest.approx(defaults.pos_p_1_s, rel=0.1)
    assert fitted.velocity_tau_s == pytest.approx(defaults.velocity_tau_s, rel=0.1)
    at_defaults = replay_surftrak(log, t0, t1).depth_rms_m()
    assert 0.7 * at_defaults < rms <= at_defaults
