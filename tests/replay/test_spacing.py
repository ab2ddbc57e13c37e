"""``--cp-per-km auto`` (docs/decisions.md "Knot spacing from the data"): the bank must choose
finer knots where the terrain has relief at the knot scale (the rocky reef) than where it is
smooth with sparse boulders (the sediment plain), choose the same way on other seeds of the
same site, and put its choice and evidence in metrics.json."""

from __future__ import annotations

from pathlib import Path

import pytest

from seaspline.errors import SettingsError
from seaspline.io.dive import Dive, read_dive
from seaspline.io.results import write_result
from seaspline.replay.config import RunConfig
from seaspline.replay.pipeline import run_dive
from seaspline.replay.runner import RunOptions, run_config
from seaspline.replay.spacing import CANDIDATES_CP_PER_KM, choose_spacing
from seaspline.sim.dive import SimConfig, simulate_dive


def _clam(tmp: Path, duration_s: float) -> Dive:
    cfg = SimConfig(site="clam-field-south", seed=3, duration_s=duration_s)
    return read_dive(simulate_dive(cfg, tmp / "d"))


def _choice(site: str, seed: int, tmp: Path) -> float:
    dive = read_dive(simulate_dive(SimConfig(site=site, seed=seed, duration_s=200.0), tmp / f"{site}-{seed}"))
    return choose_spacing(dive, RunConfig(init="dem")).cp_per_km


@pytest.mark.slow
def test_auto_picks_finer_knots_on_the_reef_than_on_the_plain_and_alike_over_seeds(tmp_path: Path) -> None:
    reef = [_choice("rocky-reef", seed, tmp_path) for seed in (1, 2)]
    plain = [_choice("sediment-plain", seed, tmp_path) for seed in (1, 2)]
    assert min(reef) > max(plain), (reef, plain)
    # Stable: the seeds of one site land at most one candidate apart.
    for picks in (reef, plain):
        steps = [CANDIDATES_CP_PER_KM.index(p) for p in picks]
        assert max(steps) - min(steps) <= 1, picks


def test_the_choice_and_its_evidence_go_into_the_metrics(tmp_path: Path) -> None:
    dive = _clam(tmp_path, 120.0)
    cfg = run_config(dive, RunOptions(cp_per_km="auto"))
    assert cfg.cp_per_km_auto
    result = run_dive(dive, cfg)
    metrics = write_result(tmp_path / "r", dive, result)
    auto = metrics["cp_per_km_auto"]
    assert metrics["cp_per_km"] == auto["cp_per_km"] == result.config.cp_per_km
    assert auto["candidates_cp_per_km"] == list(CANDIDATES_CP_PER_KM)
    errors = auto["median_abs_error_m"]
    best = min(errors)
    i = auto["candidates_cp_per_km"].index(auto["cp_per_km"])
    # The coarsest within the tolerance: every coarser candidate is outside it.
    limit = best + max(auto["tolerance"] * best, auto["noise_floor_m"])
    assert errors[i] <= limit and all(e > limit for e in errors[:i]), auto
    assert all(n > 0 for n in auto["beams"])


def test_a_spacing_that_is_neither_a_number_nor_auto_is_refused(tmp_path: Path) -> None:
    dive = _clam(tmp_path, 20.0)
    with pytest.raises(SettingsError, match="cp-per-km"):
        run_config(dive, RunOptions(cp_per_km="fine"))
