"""Damaged MCAP bags (seaspline.io.mcap_check): a bag damaged in the middle is refused with one
line naming the byte, or imports exactly what the intact bag does; never other numbers.

The bags are written by rosbags (no CRCs, as rosbags writes them) and rewritten by the mcap
library's own writer with chunk and data-section CRCs (as rosbag2's writer stores them); each
is damaged twelve ways at seeded places in its middle half: 16 bytes overwritten, deleted or
inserted."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from rosbags.rosbag2 import StoragePlugin
from tests.io.test_rosbag_import import _messages, _write_ros2

from seaspline.cli.parser import main
from seaspline.errors import RosbagError
from seaspline.io import ros_msgs as rm
from seaspline.io.dive import Dive, read_dive
from seaspline.io.mcap_check import check_mcap
from seaspline.io.rosbag_import import import_rosbag
from seaspline.sim.dive import SimConfig, simulate_dive

COLUMNS = ("t_s", "east_m", "north_m", "up_m", "heading_deg", "pitch_deg", "roll_deg", "ranges_m")


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """{"rosbags": a ROS 2 MCAP bag folder without CRCs, "crc": the same with CRCs}."""
    root = tmp_path_factory.mktemp("mcap")
    d = read_dive(simulate_dive(SimConfig(site="soquel-4", duration_s=40.0, seed=5), root / "dive"))
    plain = _write_ros2(root / "plain", _messages(d, rm.typestore(), "pose"), StoragePlugin.MCAP)
    crc = root / "crc"
    shutil.copytree(plain, crc)
    (src,) = plain.glob("*.mcap")
    dst = crc / src.name
    with open(src, "rb") as fin, open(dst, "wb") as fout:
        w = Writer(fout, compression=CompressionType.NONE, enable_crcs=True, enable_data_crcs=True)
        w.start(profile="ros2", library="mcap-python rewrite (test)")
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for schema, channel, msg in make_reader(fin).iter_messages():
            assert schema is not None
            if schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = w.register_channel(
                    channel.topic, channel.message_encoding, schemas[schema.id], channel.metadata
                )
            w.add_message(channels[channel.id], msg.log_time, msg.data, msg.publish_time, msg.sequence)
        w.finish()  # type: ignore[no-untyped-call]
    return {"rosbags": plain, "crc": crc}


def _samples(dive: Dive) -> dict[str, np.ndarray]:
    return {c: np.asarray(getattr(dive.samples, c), dtype=float) for c in COLUMNS}


def _damaged(bag: Path, out: Path, case: int) -> Path:
    (src,) = bag.glob("*.mcap")
    data = bytearray(src.read_bytes())
    rng = np.random.default_rng(case)
    pos = int(rng.integers(len(data) // 4, 3 * len(data) // 4))
    junk = rng.integers(0, 256, 16, dtype=np.uint8).tobytes()
    if case % 3 == 0:
        data[pos : pos + 16] = junk
    elif case % 3 == 1:
        del data[pos : pos + 16]
    else:
        data[pos:pos] = junk
    shutil.copytree(bag, out)
    (out / src.name).write_bytes(bytes(data))
    return out


def test_an_intact_bag_says_what_its_check_covered(bags: dict[str, Path], tmp_path: Path) -> None:
    (plain,) = bags["rosbags"].glob("*.mcap")
    (crc,) = bags["crc"].glob("*.mcap")
    a, b = check_mcap(plain), check_mcap(crc)
    assert not a.fully_checked and "no CRCs stored (written by rosbags" in a.line()
    assert b.fully_checked and b.chunks_checked == b.chunks >= 1 and "CRCs checked" in b.line()
    assert a.messages == b.messages > 0
    s = import_rosbag(bags["crc"], tmp_path / "crc")
    assert s.integrity == (b.line(),) and f"integrity: {b.line()}" in s.lines()
    import_rosbag(bags["rosbags"], tmp_path / "plain")
    want, got = _samples(read_dive(tmp_path / "plain")), _samples(read_dive(tmp_path / "crc"))
    for c in COLUMNS:
        np.testing.assert_array_equal(got[c], want[c])


@pytest.mark.parametrize("case", range(12))
def test_a_bag_with_crcs_damaged_in_the_middle_is_refused_at_the_damage(
    bags: dict[str, Path], tmp_path: Path, case: int, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = _damaged(bags["crc"], tmp_path / "bag", case)
    with pytest.raises(RosbagError, match=r"damaged or truncated MCAP at byte \d+ of \d+.*nothing imported"):
        import_rosbag(bag, tmp_path / "out")
    assert not (tmp_path / "out").exists()
    assert main(["import", "rosbag", str(bag), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "damaged or truncated MCAP" in err and "Traceback" not in err, err


@pytest.mark.parametrize("case", range(12))
def test_a_bag_without_crcs_damaged_in_the_middle_is_refused_or_imports_what_is_intact(
    bags: dict[str, Path], tmp_path: Path, case: int
) -> None:
    """Without CRCs a changed byte inside a message's numbers cannot be seen by any reader; the
    import says so (its integrity line), and a damaged structure is refused, never a crash
    (the deleted bytes made rosbags allocate 8e18 bytes before the check)."""
    import_rosbag(bags["rosbags"], tmp_path / "clean")
    clean = _samples(read_dive(tmp_path / "clean"))
    bag = _damaged(bags["rosbags"], tmp_path / "bag", case)
    try:
        summary = import_rosbag(bag, tmp_path / "out")
    except RosbagError as exc:
        assert "damaged" in str(exc) and "\n" not in str(exc)
        assert not (tmp_path / "out").exists()
        return
    assert any("cannot be detected" in line for line in summary.integrity)
    got = _samples(read_dive(tmp_path / "out"))
    if case % 3 == 0:
        return  # overwritten bytes inside a message: undetectable without a CRC, and said so
    for c in COLUMNS:
        np.testing.assert_array_equal(got[c], clean[c])
