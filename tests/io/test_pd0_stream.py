"""The PD0 stream reader (``seaspline._core.Pd0Stream``): the real PD0 logs fed in random
chunk sizes give exactly the ensembles of reading the whole file, each ensemble as soon as
its last byte arrives; a cut stream ends with the cut ensemble counted as truncated."""

from __future__ import annotations

import numpy as np
import pytest
from tests.shared_data import DATA

from seaspline._core import Pd0Stream, read_pd0

PD0 = DATA / "pd0"
LOGS = ["RDI_withBT.000", "winriver02_transect.PD0"]


def _stream(data: bytes, rng: np.random.Generator, max_chunk: int) -> tuple[dict[str, np.ndarray], Pd0Stream]:
    s = Pd0Stream()
    parts: list[dict[str, np.ndarray]] = []
    i = 0
    while i < len(data):
        k = int(rng.integers(1, max_chunk + 1))
        parts.append(s.feed(data[i : i + k]))
        i += k
    parts.append(s.finish())
    keys = ("number", "heading_deg", "bt_range_m", "rtc", "gga_time_s")
    return {key: np.concatenate([np.asarray(p[key]) for p in parts]) for key in keys}, s


@pytest.mark.parametrize("name", LOGS)
def test_real_logs_in_random_chunks_equal_the_file_reader(name: str) -> None:
    path = PD0 / name
    if not path.exists():
        pytest.skip(f"real PD0 log {name} not found in {PD0} (set SEASPLINE_DATA)")
    data = path.read_bytes()
    want = read_pd0(data)
    rng = np.random.default_rng(7)
    for max_chunk in (1, 17, 700, 5000):
        # Small chunks are slow in Python for megabytes; a prefix crossing dozens of
        # ensemble boundaries shows them (the whole file goes in 700- and 5000-byte chunks).
        prefix = {1: 20_000, 17: 100_000}.get(max_chunk)
        blob = data if prefix is None else data[:prefix]
        ref = want if prefix is None else read_pd0(blob)
        got, stream = _stream(blob, rng, max_chunk)
        assert len(got["number"]) == len(ref["number"]) > 0
        for key in got:
            np.testing.assert_array_equal(
                got[key], np.asarray(ref[key]), err_msg=f"{name} {key} chunk<={max_chunk}"
            )
        assert stream.buffered == 0


def test_ensembles_arrive_as_soon_as_complete_and_a_cut_one_is_counted() -> None:
    path = PD0 / LOGS[0]
    if not path.exists():
        pytest.skip(f"real PD0 log {LOGS[0]} not found in {PD0} (set SEASPLINE_DATA)")
    prefix = path.read_bytes()[:30000]  # ends inside an ensemble
    ref = read_pd0(prefix)
    assert ref["truncated"] >= 1
    s = Pd0Stream()
    out = s.feed(prefix)
    assert np.array_equal(out["number"], ref["number"])
    assert s.buffered > 0  # the cut ensemble, waited for
    rest = s.finish()
    assert len(rest["number"]) == 0 and rest["truncated"] == ref["truncated"]
    with pytest.raises(TypeError):
        s.feed("not bytes")  # type: ignore[arg-type]
