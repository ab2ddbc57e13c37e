"""Golden equality: ``seaspline demo`` and a 150 s ``seaspline survey`` on soquel-4 give the
metrics stored in tests/data/golden (see its README), key by key and exactly, and the demo's
replays write byte-identical commands.csv. A restructure or refactor must not move a digit."""

from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path
from typing import Any

import pytest

from seaspline.cli import main

GOLDEN = Path(__file__).parent / "data" / "golden"
UPDATE = os.environ.get("SEASPLINE_UPDATE_GOLDEN") == "1"

pytestmark = pytest.mark.slow


def _flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(d, dict):
        out: dict[str, Any] = {}
        for k, v in d.items():
            out.update(_flatten(v, f"{prefix}{k}."))
        return out
    return {prefix.rstrip("."): d}


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return bool(a == b)


def _compare(name: str, got: dict[str, Any]) -> None:
    path = GOLDEN / name
    if UPDATE:
        path.write_text(json.dumps(got, indent=2, sort_keys=True) + "\n")
        return
    want = _flatten(json.loads(path.read_text()))
    have = _flatten(got)
    assert sorted(have) == sorted(want), f"{name}: keys differ: {set(have) ^ set(want)}"
    diff = {k: (want[k], have[k]) for k in want if not _same(want[k], have[k])}
    assert not diff, f"{name}: {len(diff)} values differ (golden, now): {diff}"


def test_demo_metrics_and_commands_equal_the_golden_run(tmp_path: Path) -> None:
    assert main(["demo", "--out", str(tmp_path)]) == 0
    digests = {}
    for init in ("dem", "online"):
        run = tmp_path / f"run_{init}"
        metrics = json.loads((run / "metrics.json").read_text())
        metrics.pop("latency_ms")  # wall-clock
        _compare(f"demo_soquel-4_{init}.json", metrics)
        digests[init] = hashlib.sha256((run / "commands.csv").read_bytes()).hexdigest()
    sha_path = GOLDEN / "commands_sha256.json"
    if UPDATE:
        sha_path.write_text(json.dumps(digests, indent=2) + "\n")
    else:
        assert digests == json.loads(sha_path.read_text())


def test_survey_metrics_equal_the_golden_run(tmp_path: Path) -> None:
    args = ["survey", "--site", "soquel-4", "--duration-s", "150", "--out", str(tmp_path)]
    assert main(args) == 0
    _compare("survey_soquel-4_150s.json", json.loads((tmp_path / "survey_metrics.json").read_text()))
