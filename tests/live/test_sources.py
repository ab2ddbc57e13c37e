"""The ``--dvl`` source strings, and the A50 beams in the world frame."""

from __future__ import annotations

import numpy as np
import pytest

from seaspline.errors import LiveConfigError
from seaspline.io.waterlinked import beam_directions_world
from seaspline.live.sources import DvlSource, parse_dvl_source


@pytest.mark.parametrize(
    ("spec", "want"),
    [
        ("waterlinked:192.168.194.95", DvlSource("waterlinked", host="192.168.194.95", port=16171)),
        ("waterlinked:127.0.0.1:17000", DvlSource("waterlinked", host="127.0.0.1", port=17000)),
        ("pd0:tcp:10.0.0.2:9002", DvlSource("pd0-tcp", host="10.0.0.2", port=9002)),
        ("pd0:serial:/dev/ttyUSB0:115200", DvlSource("pd0-serial", device="/dev/ttyUSB0", baud=115200)),
        ("pd0:file:logs/dive 3.000", DvlSource("pd0-file", path="logs/dive 3.000")),
    ],
)
def test_sources_parse(spec: str, want: DvlSource) -> None:
    assert parse_dvl_source(spec) == want


@pytest.mark.parametrize(
    ("spec", "match"),
    [
        ("waterlinked:", "no host"),
        ("waterlinked:h:x", "not a number"),
        ("waterlinked:h:70000", "1-65535"),
        ("pd0:tcp:hostonly", "pd0:tcp:HOST:PORT"),
        ("pd0:serial:/dev/ttyS0:fast", "BAUD"),
        ("pd0:file:", "PATH"),
        ("nortek:1.2.3.4", "expected waterlinked"),
    ],
)
def test_bad_sources_say_what_was_expected(spec: str, match: str) -> None:
    with pytest.raises(LiveConfigError, match=match):
        parse_dvl_source(spec)


def test_level_vehicle_facing_north_has_its_beams_where_the_a50_points_them() -> None:
    d = beam_directions_world(0.0, 0.0, 0.0)
    # id 3 points forward-right (north-east) and down at 22.5 deg from the vertical.
    assert d[3, 0] > 0 and d[3, 1] > 0 and d[3, 2] == pytest.approx(-np.cos(np.radians(22.5)))
    assert d[0, 0] > 0 and d[0, 1] < 0  # id 0 aft-right: east, south
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
    turned = beam_directions_world(90.0, 0.0, 0.0)  # facing east: id 3 points south-east
    assert turned[3, 0] > 0 and turned[3, 1] < 0
    np.testing.assert_allclose(beam_directions_world(0.0, 0.0, 0.0, 90.0), turned, atol=1e-12)
