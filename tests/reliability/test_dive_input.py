"""Damaged dive folders (dive.json + samples.csv): a clear error naming file and line."""

from __future__ import annotations

from pathlib import Path

import pytest
from tests.reliability.fuzz_helpers import broken, short_fuzz

from seaspline.errors import DiveFormatError
from seaspline.io.dive import read_dive
from seaspline.reliability.memory import RSS_LIMIT_MB, big_inputs, check_big
from seaspline.reliability.seeds import dive


def test_a_byte_that_is_not_utf8_names_the_file_line_and_byte(tmp_path: Path) -> None:
    d = dive(tmp_path)
    csv = d / "samples.csv"
    lines = csv.read_bytes().split(b"\n")
    lines[3] = lines[3][:5] + b"\xb5" + lines[3][6:]
    csv.write_bytes(b"\n".join(lines))
    with pytest.raises(DiveFormatError, match=r"samples.csv:4: not UTF-8 text: byte b'\\xb5' at offset"):
        read_dive(d)


def test_a_line_without_end_is_rejected_after_a_bounded_read(tmp_path: Path) -> None:
    d = dive(tmp_path)
    csv = d / "samples.csv"
    csv.write_bytes(csv.read_bytes() + b"1" * 200_000)
    with pytest.raises(DiveFormatError, match=r"samples.csv:32: line longer than 65536"):
        read_dive(d)


def test_a_huge_dive_json_is_not_read(tmp_path: Path) -> None:
    d = dive(tmp_path)
    with open(d / "dive.json", "ab") as f:
        f.truncate(2 << 20)
    with pytest.raises(DiveFormatError, match=r"dive.json: 2097152 bytes"):
        read_dive(d)


def test_a_2_gb_sparse_samples_file_is_rejected_in_bounded_memory(tmp_path: Path) -> None:
    got = check_big("dive", big_inputs(tmp_path)["dive"])
    assert got.result.startswith("DiveFormatError") and "samples.csv:2" in got.result
    assert got.peak_rss_mb < RSS_LIMIT_MB


def test_damaged_dive_folders_follow_the_outcome_rule(tmp_path: Path) -> None:
    t = short_fuzz(tmp_path, "dive", 60, cli_every=30)
    assert (t.cases, t.cli_cases) == (60, 2)
    assert t.failures == 0, broken(t)
