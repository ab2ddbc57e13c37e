"""The live recording: a dive folder that read_dive accepts after every ping, continued (next
segment) when reopened, refusing a ping whose time does not increase."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from seaspline.io.dive import read_dive
from seaspline.io.waterlinked import A50_BEAMS
from seaspline.live.recorder import DiveRecorder, RawRecorder


def _ping(rec: DiveRecorder, t: float) -> bool:
    return rec.ping(t, (1.0 + t, 2.0, -30.0), (90.0, 1.0, -2.0), [3.0, math.nan, 3.2, 3.1], 2.9, t, math.nan)


def test_recording_is_a_dive_after_each_ping_and_continues_as_a_new_segment(tmp_path: Path) -> None:
    folder = tmp_path / "rec"
    rec = DiveRecorder(folder, A50_BEAMS)
    for t in (10.0, 10.2, 10.4):
        assert _ping(rec, t)
        d = read_dive(folder)  # valid while it is being written
        assert d.samples.t_s[-1] == t
    assert not _ping(rec, 10.4)  # time must increase
    raw = RawRecorder(folder / "raw" / "dvl.jsonl")
    raw.write(10.4, b'{"type":"velocity"}')
    raw.close()
    rec.command(10.4, 91.0, 80.0, True, "")
    rec.close()
    again = DiveRecorder(folder, A50_BEAMS)
    assert again.segment == 1 and not _ping(again, 10.3)
    assert _ping(again, 20.0) and _ping(again, 20.2)
    again.close()
    d = read_dive(folder)
    np.testing.assert_array_equal(d.samples.segment_ids, [0, 0, 0, 1, 1])
    np.testing.assert_array_equal(d.samples.ranges_m[0], [3.0, np.nan, 3.2, 3.1])
    assert [b.azimuth_deg for b in d.meta.beams] == [b.azimuth_deg for b in A50_BEAMS]
    assert d.meta.navigation == "dead_reckoned"
    assert (folder / "raw" / "dvl.jsonl").read_text().count("\n") == 1
    assert (folder / "live_commands.csv").read_text().splitlines()[1].startswith("10.4,91.0,80.0,1")
