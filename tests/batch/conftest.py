"""Shared fixtures of the batch tests: an archive of six short simulated dives."""

from __future__ import annotations

from pathlib import Path

import pytest

from seaspline.sim.dive import SimConfig, simulate_dive

N_DIVES = 6
DURATION_S = 60.0


@pytest.fixture(scope="session")
def archive6(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Six 60 s soquel-4 dives (seeds 1-6), as archive/dive-N."""
    root = tmp_path_factory.mktemp("archive6")
    for seed in range(1, N_DIVES + 1):
        simulate_dive(SimConfig(site="soquel-4", seed=seed, duration_s=DURATION_S), root / f"dive-{seed}")
    return root
