"""Shared fixtures (surface builders: tests/surfaces.py)."""

from __future__ import annotations

import os

import numpy as np
import pytest
from tests.shared_data import DATA

from seaspline.blas_threads import limit_blas_threads

# The fuzz seeds (seaspline.reliability.seeds) and the commands the tests start read the shared
# recordings from here: an installed (non-editable) package has no clone beside it.
os.environ.setdefault("SEASPLINE_DATA", str(DATA))
# As the command line runs: one BLAS thread per worker (two workers on two cores; the per-ping
# linear algebra is small; seaspline.blas_threads).
limit_blas_threads()


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261212)
