"""``seaspline export mcap``, read back with the ``mcap`` reader and decoded with the schemas
the file embeds (protobuf FileDescriptorSets through ``mcap-protobuf-support``, JSON, and ROS 2
``ros2msg`` text through ``rosbags``), not with the writer's code: channels and schemas,
message counts, poses and transforms against the dive and the commands (scipy rotations), the
mesh heights against the map, the layout's topics, and a PNG of the mesh from the file alone."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from scipy.spatial.transform import Rotation

from seaspline.cli.parser import main
from seaspline.io.dive import Dive, read_dive
from seaspline.io.map_store import load_map
from seaspline.replay.config import RunConfig
from seaspline.replay.pipeline import run_dive
from seaspline.replay.results import write_result
from seaspline.sim.dive import SimConfig, simulate_dive

LAYOUT = Path(__file__).resolve().parents[2] / "docs" / "foxglove-layout.json"


class Exported:
    def __init__(self, root: Path) -> None:
        self.dive: Dive = read_dive(
            simulate_dive(SimConfig(site="soquel-4", duration_s=60.0, seed=3), root / "dive")
        )
        self.result = root / "result"
        write_result(self.result, self.dive, run_dive(self.dive, RunConfig(init="online")))
        self.mcap = root / "dive.mcap"
        assert main(["export", "mcap", str(self.result), "--out", str(self.mcap)]) == 0
        with open(self.result / "commands.csv") as f:
            header = f.readline().strip().split(",")
            rows = [[float(v) if v else np.nan for v in line.strip().split(",")] for line in f]
        self.cmd = {h: np.array([r[i] for r in rows]) for i, h in enumerate(header)}
        self.messages: dict[str, list[tuple[int, Any]]] = {}
        self.schemas: dict[str, tuple[str, str]] = {}
        ros_store = get_typestore(Stores.ROS2_HUMBLE)
        with open(self.mcap, "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            summary = reader.get_summary()
            assert summary is not None
            for ch in summary.channels.values():
                sc = summary.schemas[ch.schema_id]
                self.schemas[ch.topic] = (sc.name, ch.message_encoding)
                if sc.encoding == "ros2msg":
                    _register(ros_store, sc.name, sc.data.decode())
            f.seek(0)
            protobuf = DecoderFactory()
            for schema, channel, message in make_reader(f).iter_messages():
                decoded: Any
                if channel.message_encoding == "cdr":
                    assert schema is not None
                    decoded = ros_store.deserialize_cdr(message.data, schema.name)
                elif channel.message_encoding == "json":
                    decoded = json.loads(message.data)
                else:
                    decoder = protobuf.decoder_for(channel.message_encoding, schema)
                    assert decoder is not None
                    decoded = decoder(message.data)
                self.messages.setdefault(channel.topic, []).append((message.log_time, decoded))


def _register(store: Any, name: str, text: str) -> None:
    """Register a ``ros2msg`` schema (the main definition, then ``MSG: type`` sections) with
    rosbags, skipping types the store already knows."""
    parts = re.split(r"^=+\s*$", text, flags=re.M)
    types: dict[str, Any] = {}
    for i, part in enumerate(parts):
        body = part.strip("\n")
        if i == 0:
            typename = name
        else:
            first, _, body = body.partition("\n")
            typename = first.removeprefix("MSG: ").strip()
            if "/msg/" not in typename:
                typename = typename.replace("/", "/msg/")
        if typename not in store.types:
            types.update(get_types_from_msg(body, typename))
    store.register(types)


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> Exported:
    return Exported(tmp_path_factory.mktemp("mcap"))


def test_channels_schemas_and_counts(exported: Exported) -> None:
    n = len(exported.dive.samples)
    valid = int((exported.cmd["valid"] > 0).sum())
    assert 0 < valid < n or valid == n
    want = {
        "/map": ("foxglove.SceneUpdate", "protobuf"),
        "/vehicle/pose": ("foxglove.PoseInFrame", "protobuf"),
        "/tf": ("foxglove.FrameTransform", "protobuf"),
        "/command/arrows": ("foxglove.SceneUpdate", "protobuf"),
        "/dvl/beams": ("foxglove.SceneUpdate", "protobuf"),
        "/command": ("seaspline.Command", "json"),
        "/ros/vehicle/pose": ("geometry_msgs/msg/PoseStamped", "cdr"),
        "/ros/command/camera_axis": ("geometry_msgs/msg/Vector3Stamped", "cdr"),
        "/ros/dvl": ("marine_acoustic_msgs/msg/Dvl", "cdr"),
    }
    assert exported.schemas == want
    counts = {t: len(m) for t, m in exported.messages.items()}
    with np.load(exported.result / "map_history.npz") as h:
        snapshots = len(h["t_s"])
    assert snapshots >= 2
    assert counts == {
        "/map": snapshots + 1,
        "/vehicle/pose": n,
        "/tf": n + valid,
        "/command/arrows": valid,
        "/dvl/beams": n,
        "/command": n,
        "/ros/vehicle/pose": n,
        "/ros/command/camera_axis": valid,
        "/ros/dvl": n,
    }


def _forward(q: Any) -> np.ndarray:
    return np.asarray(Rotation.from_quat([q.x, q.y, q.z, q.w]).apply([1.0, 0.0, 0.0]))


def test_poses_equal_the_dive(exported: Exported) -> None:
    s = exported.dive.samples
    h, p = np.radians(s.heading_deg), np.radians(s.pitch_deg)
    forward_enu = np.column_stack([np.sin(h) * np.cos(p), np.cos(h) * np.cos(p), np.sin(p)])
    for i, (t_ns, m) in enumerate(exported.messages["/vehicle/pose"]):
        assert t_ns == round(s.t_s[i] * 1e9)
        assert m.frame_id == "world"
        pos = m.pose.position
        np.testing.assert_allclose([pos.x, pos.y, pos.z], s.position_m[i], atol=1e-9)
        np.testing.assert_allclose(_forward(m.pose.orientation), forward_enu[i], atol=1e-9)
    for i, (_, m) in enumerate(exported.messages["/ros/vehicle/pose"]):
        pos = m.pose.position
        np.testing.assert_allclose([pos.x, pos.y, pos.z], s.position_m[i], atol=1e-9)
        np.testing.assert_allclose(_forward(m.pose.orientation), forward_enu[i], atol=1e-9)
    for i, (_, m) in enumerate(exported.messages["/ros/dvl"]):
        np.testing.assert_array_equal(np.where(m.range > 0, m.range, np.nan), s.ranges_m[i])


def test_transforms_compose_to_the_commanded_camera_axis(exported: Exported) -> None:
    cmd = exported.cmd
    valid = np.flatnonzero(cmd["valid"] > 0)
    world_vehicle: dict[int, Rotation] = {}
    vehicle_camera: dict[int, Rotation] = {}
    for t_ns, m in exported.messages["/tf"]:
        r = Rotation.from_quat([m.rotation.x, m.rotation.y, m.rotation.z, m.rotation.w])
        key = (m.parent_frame_id, m.child_frame_id)
        assert key in (("world", "vehicle"), ("vehicle", "camera"))
        (world_vehicle if key[0] == "world" else vehicle_camera)[t_ns] = r
    times = [t for t, _ in exported.messages["/vehicle/pose"]]
    h, t = np.radians(cmd["heading_deg"]), np.radians(cmd["tilt_deg"])
    axis = np.column_stack([np.sin(h) * np.cos(t), np.cos(h) * np.cos(t), -np.sin(t)])
    assert sorted(vehicle_camera) == [times[i] for i in valid]
    ros_axis = dict(exported.messages["/ros/command/camera_axis"])
    for i in valid:
        composed = world_vehicle[times[i]] * vehicle_camera[times[i]]
        np.testing.assert_allclose(composed.apply([1.0, 0.0, 0.0]), axis[i], atol=1e-9)
        v = ros_axis[times[i]].vector
        np.testing.assert_allclose([v.x, v.y, v.z], axis[i], atol=1e-12)
    plotted = [m for _, m in exported.messages["/command"]]
    np.testing.assert_allclose(
        [np.nan if m["heading_deg"] is None else m["heading_deg"] for m in plotted], cmd["heading_deg"]
    )


def _mesh(exported: Exported, k: int = -1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ``k``-th ``/map`` mesh in log-time order (default: the last, the final map)."""
    _, update = sorted(exported.messages["/map"], key=lambda m: m[0])[k]
    (entity,) = update.entities
    (tri,) = entity.triangles
    pts = np.array([[p.x, p.y, p.z] for p in tri.points])
    colours = np.array([[c.r, c.g, c.b] for c in tri.colors])
    return pts, np.asarray(tri.indices).reshape(-1, 3), colours


def test_mesh_heights_are_the_map_surface_and_colour_follows_sigma(exported: Exported) -> None:
    pts, tris, colours = _mesh(exported)
    assert len(tris) > 100
    used = np.unique(tris)
    z, sigma = load_map(exported.result / "map.zarr").height(pts[used, 0], pts[used, 1])
    np.testing.assert_allclose(pts[used, 2], z, atol=1e-9)
    # Colour: red rises with sigma (monotone), blue falls.
    order = np.argsort(sigma)
    assert np.all(np.diff(colours[used][order, 0]) >= -1e-12)
    assert np.all(np.diff(colours[used][order, 2]) <= 1e-12)
    assert colours[used, 0].max() - colours[used, 0].min() > 0.5


def test_map_updates_over_time_are_the_history_snapshots(exported: Exported) -> None:
    maps = sorted(exported.messages["/map"], key=lambda m: m[0])
    with np.load(exported.result / "map_history.npz") as h:
        t_s, up = h["t_s"], h["up_m"]
        east, north = h["east_m"], h["north_m"]
    times = [t for t, _ in maps]
    assert times == sorted(times) and len(set(times)) == len(times)
    # At most one per few seconds: the history's interval.
    assert np.all(np.diff(t_s) >= 14.9)
    for k in range(len(t_s)):
        pts, tris, _ = _mesh(exported, k)
        used = np.unique(tris)
        np.testing.assert_allclose(pts[:, 0], east.ravel())
        np.testing.assert_allclose(pts[:, 1], north.ravel())
        np.testing.assert_allclose(pts[used, 2], up[k].ravel()[used], atol=1e-6)
    # The map learned during the dive: its first and last snapshots differ.
    assert np.nanmax(np.abs(up[-1] - up[0])) > 0.01


@pytest.fixture(scope="module")
def with_images(
    exported: Exported, tmp_path_factory: pytest.TempPathFactory
) -> tuple[Path, list[bytes], list[float]]:
    """The result with three survey images (a survey controller folder's layout) exported."""
    import shutil

    import matplotlib.pyplot as plt

    root = tmp_path_factory.mktemp("images")
    result = root / "result"
    shutil.copytree(exported.result, result)
    (result / "images").mkdir()
    t_s = [float(exported.dive.samples.t_s[k]) for k in (10, 50, 90)]
    for k in range(3):
        plt.imsave(
            result / "images" / f"img_{k:04d}.png",
            np.full((8, 8), 0.2 * (k + 1)),
            cmap="gray",
            vmin=0,
            vmax=1,
        )
    (result / "images.csv").write_text("t_s,east_m\n" + "".join(f"{t!r},0.0\n" for t in t_s))
    out = root / "with_images.mcap"
    assert main(["export", "mcap", str(result), "--dive", str(exported.dive.path), "--out", str(out)]) == 0
    pngs = [(result / "images" / f"img_{k:04d}.png").read_bytes() for k in range(3)]
    return out, pngs, t_s


def _image_messages(path: Path) -> tuple[set[str], list[tuple[int, Any]]]:
    topics: set[str] = set()
    got = []
    protobuf = DecoderFactory()
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            topics.add(channel.topic)
            if channel.topic == "/camera/image":
                assert schema is not None and schema.name == "foxglove.CompressedImage"
                decoder = protobuf.decoder_for(channel.message_encoding, schema)
                assert decoder is not None
                got.append((message.log_time, decoder(message.data)))
    return topics, got


def test_survey_images_become_compressed_images(with_images: tuple[Path, list[bytes], list[float]]) -> None:
    path, pngs, t_s = with_images
    _, got = _image_messages(path)
    assert [t for t, _ in got] == [round(t * 1e9) for t in t_s]
    assert [m.data for _, m in got] == pngs
    assert all(m.format == "png" and m.frame_id == "camera" for _, m in got)


def test_layout_names_only_exported_topics(with_images: tuple[Path, list[bytes], list[float]]) -> None:
    layout = json.loads(LAYOUT.read_text())
    text = json.dumps(layout["configById"])
    topics = set(re.findall(r'"(/[a-z_/]+)(?:\.[a-z_]+)?"', text)) - {
        "/move_base_simple/goal",
        "/clicked_point",
        "/initialpose",
    }
    exported_topics, _ = _image_messages(with_images[0])
    assert {"/map", "/command", "/camera/image"} <= topics
    assert topics <= exported_topics, topics - exported_topics


def test_mesh_renders_to_png_from_the_file_alone(exported: Exported, tmp_path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.tri import Triangulation

    pts, tris, _ = _mesh(exported)
    fig, ax = plt.subplots(figsize=(4, 4), dpi=80)
    tri = Triangulation(pts[:, 0], pts[:, 1], tris)
    ax.tripcolor(tri, pts[:, 2], shading="gouraud")
    ax.set_aspect("equal")
    ax.set_axis_off()
    out = tmp_path / "mesh.png"
    fig.savefig(out)
    plt.close(fig)
    img = plt.imread(out)
    # The mesh covers the picture's middle with more than one colour (the relief shows).
    middle = img[img.shape[0] // 3 : 2 * img.shape[0] // 3, img.shape[1] // 3 : 2 * img.shape[1] // 3, :3]
    assert middle.reshape(-1, 3).std(axis=0).max() > 0.02
    assert not np.all(middle > 0.99)


def test_export_of_a_folder_that_is_not_a_result_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["export", "mcap", str(tmp_path), "--out", str(tmp_path / "x.mcap")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "run.json" in err
    assert not (tmp_path / "x.mcap").exists()
