"""The soak harness's short version (CI): a quarter of an hour of simulated survey at 5 Hz
through the pipeline step with the live loop's bounded records. The 24-hour figures are in
docs/reliability.md ("Long running"); ``python -m seaspline.reliability soak --hours 24``."""

from __future__ import annotations

from seaspline.reliability.soak import SoakSettings, lawnmower, soak


def test_a_quarter_hour_soak_keeps_the_covariance_healthy_and_memory_flat() -> None:
    settings = SoakSettings(hours=0.25, check_every=1500, step_records=200)
    report = soak(settings)
    v = report.verdict()
    assert report.pings == 4500 and len(report.checks) == 3
    assert v["nan"] == 0 and v["valid_fraction"] > 0.95
    assert v["min_eigenvalue"] > 0.0 and v["max_asymmetry"] <= 1e-12
    assert v["rss_growth"] < 0.05
    # The step's records are bounded: at most twice what it is told to keep.
    assert settings.step_records <= report.records_kept < 2 * settings.step_records
    # The window moved over new ground and created tiles as it went.
    assert report.checks[-1].map_tiles >= report.checks[0].map_tiles >= 1


def test_the_lawnmower_is_closed_and_covers_the_square() -> None:
    route = lawnmower(100.0, 25.0)
    assert (route[0] == route[-1]).all()
    assert route[:, 0].min() == -50.0 and route[:, 0].max() == 50.0
    assert route[:, 1].min() == -50.0 and route[:, 1].max() == 50.0
