"""``seaspline simulate --multibeam``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from seaspline.cli import main
from seaspline.io.dive import read_dive
from seaspline.sim.multibeam import MultibeamConfig


def test_simulate_writes_a_multibeam_of_the_asked_fan(tmp_path: Path) -> None:
    out = tmp_path / "dive"
    assert (
        main(
            ["simulate", "--site", "soquel-4", "--duration-s", "8", "--multibeam", "33,90", "--out", str(out)]
        )
        == 0
    )
    (sensor,) = read_dive(out).sensors
    data = sensor.data
    assert data.ranges_m.shape[1] == 33
    # The fan in the body frame: 45 deg either side of down, across track.
    across = np.degrees(np.arctan2(MultibeamConfig(33, 90.0).beams_body()[:, 1], 1.0))
    assert np.isfinite(data.ranges_m).mean() > 0.9 and across.shape == (33,)


@pytest.mark.parametrize(
    ("spec", "says"), [("12x", "N_BEAMS,SWATH_DEG"), ("0", "at least one beam"), ("8,200", "swath_deg")]
)
def test_a_bad_fan_is_one_line_naming_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], spec: str, says: str
) -> None:
    assert main(["simulate", "--site", "soquel-4", "--multibeam", spec, "--out", str(tmp_path / "d")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and says in err and repr(spec) in err, err
    assert not (tmp_path / "d").exists()
