"""Coverage-guided fuzzing (atheris) of the file readers, the CI-sized run: every input judged
by the outcome rule, none may break it, and the instrumentation must see the readers' code
(coverage grows past the seed's)."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest
from tests.shared_data import recording_or_skip

from seaspline.reliability.coverage_fuzz import FILE_OF, run
from seaspline.reliability.targets import TARGETS

if sys.platform != "linux":
    pytest.skip("atheris ships Linux wheels only", allow_module_level=True)


@pytest.mark.parametrize("target", sorted(FILE_OF))
def test_coverage_guided_inputs_follow_the_outcome_rule(tmp_path: Path, target: str) -> None:
    recording = TARGETS[target].recording
    if recording is not None:
        recording_or_skip(recording)
    r = run(target, 1500, tmp_path, seed=7)
    assert r.returncode == 0 and not r.crash_files, (tmp_path / f"{target}.log").read_text()[-3000:]
    m = re.search(r"cov: (\d+)", r.last_status)
    # libFuzzer ends with "#N DONE", N the executions: the 1500 asked, or a few more (it once
    # said #1502 on CI, 2026-12-25), never fewer.
    done = re.match(r"#(\d+)\s+DONE", r.last_status)
    assert done is not None and int(done.group(1)) >= 1500, r.last_status
    assert m is not None and int(m.group(1)) >= 15, r.last_status
