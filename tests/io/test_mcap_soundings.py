"""A range sensor's soundings in ``seaspline export mcap``, read back with the
independent ``mcap`` reader and the protobuf schema the file embeds (``mcap-protobuf-support``),
not with the writer's code: one ``foxglove.PointCloud`` per ping on ``/sensors/mb0/soundings``
whose points (the cloud's pose plus its float32 offsets) are ``SensorData.points_m()``, as many
as the finite soundings, at the pings' times; a DVL-only dive's file has no such channel and
every other message byte for byte the same. And ``export-map`` of a result with a sensor dive.

The result is the DVL-only dive's replay, exported with the multibeam dive (whose
``samples.csv`` is byte-identical: the simulator draws the multibeam from its own random
stream), so that a difference in any other message is the export's, not the map's; the export
of a replay that used two sensors is tests/replay/test_two_sensors.py's."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rasterio
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from seaspline.cli.parser import main
from seaspline.io.dive import Dive, read_dive
from seaspline.io.sensors import SensorData
from seaspline.replay.config import RunConfig
from seaspline.replay.pipeline import run_dive
from seaspline.replay.results import write_result
from seaspline.sim.dive import SimConfig, simulate_dive
from seaspline.sim.multibeam import MultibeamConfig

SIM = SimConfig(site="soquel-4", duration_s=60.0, seed=3)
TOPIC = "/sensors/mb0/soundings"


def _messages(path: Path) -> dict[str, list[tuple[int, bytes, str]]]:
    """topic -> [(log_time, raw data, schema name)] in file order."""
    out: dict[str, list[tuple[int, bytes, str]]] = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            name = schema.name if schema is not None else ""
            out.setdefault(channel.topic, []).append((message.log_time, bytes(message.data), name))
    return out


def _decoded(path: Path, topic: str) -> list[tuple[int, Any]]:
    protobuf = DecoderFactory()
    got = []
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(topics=[topic]):
            assert schema is not None and channel.message_encoding == "protobuf"
            decoder = protobuf.decoder_for(channel.message_encoding, schema)
            assert decoder is not None
            got.append((message.log_time, decoder(message.data)))
    return got


class Exported:
    def __init__(self, root: Path) -> None:
        self.dvl_dive: Dive = read_dive(simulate_dive(SIM, root / "dvl"))
        mb = dataclasses.replace(SIM, multibeam=MultibeamConfig(n_beams=128, swath_deg=120.0))
        self.mb_dive: Dive = read_dive(simulate_dive(mb, root / "mb"))
        assert (root / "dvl" / "samples.csv").read_bytes() == (root / "mb" / "samples.csv").read_bytes()
        self.result = root / "result"
        write_result(self.result, self.dvl_dive, run_dive(self.dvl_dive, RunConfig(init="online")))
        self.dvl_mcap, self.mb_mcap = root / "dvl.mcap", root / "mb.mcap"
        assert main(["export", "mcap", str(self.result), "--out", str(self.dvl_mcap)]) == 0
        mb_dive = str(self.mb_dive.path)
        assert main(["export", "mcap", str(self.result), "--dive", mb_dive, "--out", str(self.mb_mcap)]) == 0
        self.data: SensorData = self.mb_dive.sensors[0].data


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> Exported:
    return Exported(tmp_path_factory.mktemp("soundings"))


def test_one_point_cloud_per_ping_holds_every_finite_sounding(exported: Exported) -> None:
    data = exported.data
    clouds = _decoded(exported.mb_mcap, TOPIC)
    assert len(clouds) == len(data) == 300
    # The pings' times: the samples' clock plus the dive's t0 (0 for a simulated dive), in ns,
    # as the log time and the message's own stamp.
    want_ns = [round(float(t) * 1e9) for t in data.t_s]
    assert [t for t, _ in clouds] == want_ns
    assert [m.timestamp.seconds * 1_000_000_000 + m.timestamp.nanos for _, m in clouds] == want_ns
    truth = data.points_m()
    n_points = 0
    worst = 0.0
    for j, (_, m) in enumerate(clouds):
        assert m.frame_id == "world" and m.point_stride == 24
        # The numeric types by name, from the file's own schema (its enum).
        types = m.fields[0].DESCRIPTOR.fields_by_name["type"].enum_type.values_by_number
        fields = {f.name: (f.offset, types[f.type].name) for f in m.fields}
        assert fields == {
            "x": (0, "FLOAT32"),
            "y": (4, "FLOAT32"),
            "z": (8, "FLOAT32"),
            "range_m": (12, "FLOAT32"),
            "sigma_m": (16, "FLOAT32"),
            "beam": (20, "UINT16"),
        }
        rec = np.frombuffer(
            m.data,
            dtype=np.dtype(
                {
                    "names": ["x", "y", "z", "range_m", "sigma_m", "beam"],
                    "formats": ["<f4"] * 5 + ["<u2"],
                    "offsets": [0, 4, 8, 12, 16, 20],
                    "itemsize": 24,
                }
            ),
        )
        q = m.pose.orientation
        assert (q.x, q.y, q.z, q.w) == (0.0, 0.0, 0.0, 1.0)
        p = m.pose.position
        pose = np.array([p.x, p.y, p.z])
        np.testing.assert_array_equal(pose, data.origin_m[j])  # float64, exact
        finite = np.flatnonzero(np.isfinite(data.ranges_m[j]))
        np.testing.assert_array_equal(rec["beam"], finite)
        got = pose + np.column_stack([rec["x"], rec["y"], rec["z"]]).astype(float)
        # float32 offsets of at most the ping's longest range: half an ulp each.
        tol = float(np.nanmax(data.ranges_m[j])) * 2.0**-24 * 1.01 if len(finite) else 0.0
        err = np.abs(got - truth[j, finite]).max() if len(finite) else 0.0
        assert err <= tol, (j, err, tol)
        worst = max(worst, err)
        np.testing.assert_allclose(rec["range_m"], data.ranges_m[j, finite], rtol=2.0**-24)
        np.testing.assert_allclose(rec["sigma_m"], data.sigma_m[j, finite], rtol=2.0**-24)
        n_points += len(rec)
    assert n_points == int(np.isfinite(data.ranges_m).sum())
    # Some beams have no sounding (off the swath's ground): the count is of the finite ones.
    assert n_points < data.ranges_m.size
    print(f"{n_points} soundings in {len(clouds)} clouds, worst |error| {worst:.3g} m")
    assert 0 < worst < 1e-5


def test_a_dvl_only_dive_has_no_soundings_channel_and_the_rest_is_unchanged(exported: Exported) -> None:
    dvl, mb = _messages(exported.dvl_mcap), _messages(exported.mb_mcap)
    assert not any(t.startswith("/sensors/") for t in dvl)
    assert set(mb) - set(dvl) == {TOPIC}
    assert {name for _, _, name in mb[TOPIC]} == {"foxglove.PointCloud"}
    for topic, messages in dvl.items():
        assert mb[topic] == messages, topic


def test_map_export_of_a_result_with_a_sensor_dive(exported: Exported, tmp_path: Path) -> None:
    """The GeoTIFF of the result exported with the multibeam dive as its run's dive: the same as
    the DVL-only dive's while the replay used no sensor (metrics.json has no ``sensors``), and
    with the soundings counted as ground seen once metrics.json says the sensor's rays were
    used (written here by hand, over the DVL-only replay: the export reads that count, not the
    map)."""
    result = tmp_path / "result"
    shutil.copytree(exported.result, result)
    run = json.loads((result / "run.json").read_text())
    run["dive"] = str(exported.mb_dive.path)
    (result / "run.json").write_text(json.dumps(run))

    def export(folder: Path, name: str) -> tuple[np.ndarray, np.ndarray, Any]:
        out = tmp_path / name
        assert main(["export-map", str(folder), "--out", str(out), "--resolution-m", "1"]) == 0
        with rasterio.open(out) as r:
            return r.read(1), r.read(2), r.transform

    base_z, base_s, base_t = export(exported.result, "dvl.tif")
    z, s, t = export(result, "mb-unused.tif")
    assert t == base_t
    np.testing.assert_array_equal(z, base_z)
    np.testing.assert_array_equal(s, base_s)

    metrics = json.loads((result / "metrics.json").read_text())
    metrics["sensors"] = {"mb0": {"used": int(np.isfinite(exported.data.ranges_m).sum())}}
    (result / "metrics.json").write_text(json.dumps(metrics))
    z2, _, t2 = export(result, "mb-used.tif")
    seen_before = int((base_z != -9999.0).sum())
    seen = int((z2 != -9999.0).sum())
    # The swath reaches further across track than the DVL's four beams: more ground seen, and
    # every sounding's cell has data.
    print(f"cells with data: {seen_before} (DVL hits) -> {seen} (and the soundings)")
    assert seen > seen_before
    pts = exported.data.points_m()[..., :2].reshape(-1, 2)
    pts = pts[np.isfinite(pts).all(axis=-1)]
    col, row = ~t2 @ (pts[:, 0], pts[:, 1])
    col, row = np.floor(col).astype(int), np.floor(row).astype(int)
    inside = (row >= 0) & (row < z2.shape[0]) & (col >= 0) & (col < z2.shape[1])
    assert inside.all()
    assert np.all(z2[row, col] != -9999.0)
