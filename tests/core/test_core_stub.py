"""The type stub ``python/seaspline/_core.pyi`` matches the compiled extension.

``mypy.stubtest`` imports ``seaspline._core`` and compares every module member, class,
method, property and signature (names, kinds, defaults) with the stub; a member missing from
either side or a signature that differs fails here. Nothing is allowlisted.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def test_core_stub_matches_the_extension() -> None:
    pytest.importorskip("mypy.stubtest", reason="mypy is a dev dependency: pip install -e '.[dev]'")
    run = subprocess.run(
        [sys.executable, "-m", "mypy.stubtest", "seaspline._core"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    report = run.stdout + run.stderr
    assert run.returncode == 0, f"stubtest found differences between _core.pyi and the extension:\n{report}"
    assert "Success" in report, report
