"""The step's records are columns: every per-sample record has one entry per sample, a ping the
input screen drops included (a dropped ping once left ``survey_plane`` one short, so the
metrics' share of samples the survey-scale plane set was taken over the kept pings)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from seaspline.io.dive import read_dive
from seaspline.replay.config import RunConfig
from seaspline.replay.pipeline import run_dive
from seaspline.sim.dive import SimConfig, simulate_dive

#: Records with one entry per used beam, not per sample.
PER_BEAM = {"nis"}


def test_every_per_sample_record_has_one_entry_per_sample_with_a_dropped_ping(tmp_path: Path) -> None:
    out = simulate_dive(SimConfig(site="soquel-4", seed=2, duration_s=40.0), tmp_path / "d")
    lines = (out / "samples.csv").read_text().splitlines()
    header = lines[0].split(",")
    # Two samples with the time of the one before: the screen drops them as duplicates.
    for row in (60, 120):
        cells = lines[row + 1].split(",")
        cells[header.index("t_s")] = lines[row].split(",")[header.index("t_s")]
        lines[row + 1] = ",".join(cells)
    (out / "samples.csv").write_text("\n".join(lines) + "\n")
    dive = read_dive(out)
    result = run_dive(dive, RunConfig(init="dem", cp_per_km=100.0))
    assert result.faults is not None
    detected = result.faults["detected"]
    assert isinstance(detected, dict) and detected["time_backwards"]["count"] == 2, detected
    n = len(dive.samples)
    lengths = {
        f.name: len(getattr(result.records, f.name))
        for f in dataclasses.fields(result.records)
        if f.name not in PER_BEAM
    }
    assert all(v == n for v in lengths.values()), {k: v for k, v in lengths.items() if v != n}
