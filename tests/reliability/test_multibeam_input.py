"""Damaged multibeam logs through ``seaspline import multibeam`` as the fuzz harness damages the
PD0 log: truncated, bit-flipped and garbage-inserted copies of prefixes of the shared XTF
(R2Sonic BTH0) and GSF (EM302) files, each case in a process of its own (libgsf is C: a crash
in it is a case's crash, not the test's), judged by the outcome rule: an import, or one clear
line naming the file, never a traceback, a hang, a crash or a partial dive folder. ``gsf_pings``
damages only the bytes from the first ping on (the seed's first 2 MB are attitude records)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from tests.reliability.fuzz_helpers import broken, short_fuzz
from tests.shared_data import recording_or_skip

from seaspline.reliability.seeds import GSF_SEED_PINGS, gsf, gsf_first_ping, xtf
from seaspline.reliability.targets import TARGETS, damaged_copy


@pytest.mark.parametrize(("target", "n_cases"), [("xtf", 6), ("gsf", 1), ("gsf_pings", 2)])
def test_damaged_multibeam_logs_follow_the_outcome_rule(tmp_path: Path, target: str, n_cases: int) -> None:
    recording = TARGETS[target].recording
    assert recording is not None
    recording_or_skip(recording)
    t = short_fuzz(tmp_path, target, n_cases)
    assert t.cases == n_cases and t.cli_cases == 1
    assert t.failures == 0, broken(t)


def test_the_seeds_are_prefixes_that_import(tmp_path: Path) -> None:
    """The seeds import whole (the damage is what makes a case fail), and ``gsf_pings``
    keeps the bytes before the first ping."""
    import random

    from seaspline.io.multibeam import import_multibeam

    x = recording_or_skip(TARGETS["xtf"].recording or "")
    g = recording_or_skip(TARGETS["gsf"].recording or "")
    xs, gs = xtf(tmp_path), gsf(tmp_path)
    assert x.read_bytes().startswith(xs.read_bytes()) and g.read_bytes().startswith(gs.read_bytes())
    assert import_multibeam(xs, tmp_path / "x").pings == 27
    assert import_multibeam(gs, tmp_path / "g").pings == GSF_SEED_PINGS
    data = gs.read_bytes()
    head = gsf_first_ping(data)
    assert head == 2_073_568
    for k in range(5):
        case, how = damaged_copy(TARGETS["gsf_pings"], gs, tmp_path / f"c{k}", random.Random(k))
        assert case.read_bytes()[:head] == data[:head] and f"from byte {head}" in how


def test_an_xtf_navigation_record_off_the_globe_is_dropped_not_a_store_error(tmp_path: Path) -> None:
    """Found by the campaign (2 of 160 XTF cases, seed 1): a bit-flipped exponent made a
    navigation record's latitude 1.3e40; projected, the pings' origins were NaN and the import
    stopped on the sensor store's check of its own temporary file, an error naming that file
    rather than the input. Such records (and attitude beyond +-90 deg pitch) are now dropped
    and counted."""
    import struct

    from pyxtf import xtf_ctypes as xc

    from seaspline.io.multibeam import import_multibeam

    recording_or_skip(TARGETS["xtf"].recording or "")
    data = bytearray(xtf(tmp_path).read_bytes())
    lat_at = 1024 + xc.XTFPosRawNavigation.RawYcoordinate.offset  # the first packet: navigation
    assert data[1026] == 107
    struct.pack_into("<d", data, lat_at, 1.284799e40)
    pitch_at = 1088 + xc.XTFAttitudeData.Pitch.offset  # the second: attitude
    assert data[1090] == 3
    struct.pack_into("<f", data, pitch_at, 3e30)
    bad = tmp_path / "bad.xtf"
    bad.write_bytes(bytes(data))
    summary = import_multibeam(bad, tmp_path / "d")
    assert summary.pings == 27
    assert any("1 navigation and 1 attitude records" in line for line in summary.lines())


def test_a_ping_time_bit_flipped_forward_drops_that_ping_only(tmp_path: Path) -> None:
    """Found by the campaign (1 of 691 XTF cases, seed 1): ping 4's time jumped 1.1 s ahead;
    the next pings, each later than its predecessor but before it, were kept out of order and
    the sensor store refused the dive naming its temporary file. The longest increasing run is
    kept now: one ping dropped, 26 imported."""
    import struct

    from seaspline.io.multibeam import import_multibeam
    from seaspline.io.xtf_multibeam import PING_HEADER_BYTES, longest_increasing, walk

    recording_or_skip(TARGETS["xtf"].recording or "")
    seed = xtf(tmp_path)
    data = bytearray(seed.read_bytes())
    pings = [p for p in _packets(bytes(data)) if p[0] == 65]
    at = pings[4][1] + PING_HEADER_BYTES + 12 + 28  # BTH0 header; H0: name, size, model, serial
    (sec,) = struct.unpack_from(">I", data, at)
    struct.pack_into(">I", data, at, sec + 1)
    bad = tmp_path / "bad.xtf"
    bad.write_bytes(bytes(data))
    t = [b.t_unix_s for b in walk(bad).pings]
    assert t[4] > t[5] > t[3]
    summary = import_multibeam(bad, tmp_path / "d")
    assert summary.pings == 26
    assert any("dropped for time: 1" in line for line in summary.lines())
    np.testing.assert_array_equal(
        longest_increasing(np.array([1.0, 2.0, 9.0, 3.0, 4.0, 0.5, 5.0])), [0, 1, 3, 4, 6]
    )
    assert len(longest_increasing(np.array([]))) == 0


def _packets(data: bytes) -> list[tuple[int, int]]:
    """(type, offset) of each XTF packet after the 1024-byte file header."""
    import struct

    off, out = 1024, []
    while off + 14 <= len(data):
        _, kind, _, _, _, _, size = struct.unpack_from("<HBBHHHI", data, off)
        if size < 14:
            break
        out.append((kind, off))
        off += size
    return out


@pytest.mark.slow
def test_multibeam_fuzz_campaign(tmp_path: Path) -> None:
    """The long campaign (28 s on the shared VM with 150 XTF cases; now 120): 120 XTF cases, 8
    GSF cases damaged anywhere and 8 from the first ping on, the command line for every 25th."""
    recording_or_skip(TARGETS["gsf"].recording or "")
    for target, n in (("xtf", 120), ("gsf", 8), ("gsf_pings", 8)):
        t = short_fuzz(tmp_path / target, target, n, cli_every=25)
        assert t.cases == n, target
        assert t.failures == 0, (target, broken(t))
        assert t.ok + t.errors == n + t.cli_cases
