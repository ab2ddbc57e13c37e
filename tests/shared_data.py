"""Where the tests find the third-party recordings of ``shared/data`` (sources and licences in
its README): ``$SEASPLINE_DATA``, else ``../shared/data`` beside the clone. Tests that need one
skip with the path they looked in, so a fresh clone without the data still passes."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

_CLONE = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("SEASPLINE_DATA") or _CLONE.parent / "shared" / "data")


def recording_or_skip(relative: str) -> Path:
    """``DATA / relative``, or skip the calling test saying where it looked."""
    path = DATA / relative
    if not path.exists():
        pytest.skip(f"shared recording {relative} not found in {DATA} (set SEASPLINE_DATA)")
    return path
