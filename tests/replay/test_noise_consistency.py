"""The replay's noise is consistent with its innovations by default: on simulated dives whose
true noise is known to be far below the stated one (the depth sensor is good to 2 cm, the
stated position sigma is 0.3 m in every axis), the normalised innovation squared averages
near 1 with the defaults, and far below 1 with the stated noise held
(docs/decisions/12-noise-consistency.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from seaspline.io.dive import read_dive
from seaspline.replay.runner import RunOptions, replay_to_folder
from seaspline.sim.dive import SimConfig, simulate_dive

#: The stated noise held: the defaults until 2026-12-22 (as docs/results.md gives them).
STATED = ("noise_scale_min=1", "navigation_correlation_m=0")


def _metrics(dive: Path, out: Path, settings: tuple[str, ...]) -> dict[str, Any]:
    # As `seaspline run DIVE --out OUT --cp-per-km 50 --set ...`.
    return replay_to_folder(read_dive(dive), out, RunOptions(init="dem", cp_per_km=50.0, settings=settings))


@pytest.mark.slow
@pytest.mark.parametrize("site", ["soquel-4", "sediment-plain"])
def test_the_default_noise_matches_the_innovations(site: str, tmp_path: Path) -> None:
    dive = simulate_dive(SimConfig(site=site, seed=4, duration_s=600.0), tmp_path / "dive")
    default = _metrics(dive, tmp_path / "default", ())
    stated = _metrics(dive, tmp_path / "stated", STATED)
    nis, nis_stated = default["filter"]["nis_mean"], stated["filter"]["nis_mean"]
    # The estimate steps the noise down from the stated level in the first minute; the mean
    # over the dive includes that transient.
    assert 0.8 <= nis <= 1.2, nis
    assert nis_stated < 0.3, nis_stated
    assert default["noise_scale"]["median"] < 0.5, default["noise_scale"]
    assert stated["noise_scale"]["median"] == 1.0
    # Consistent noise gates out a tail, not the data: at most 2 % of the beams.
    f = default["filter"]
    assert f["beams_rejected"] <= 0.02 * (f["beams_used"] + f["beams_rejected"]), f
