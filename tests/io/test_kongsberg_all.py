"""``seaspline import multibeam`` on real Kongsberg EM ``.all`` logs (tests/data/kongsberg,
themachinethatgoesping's unit-test files): the rays seaspline builds (origin + range x
direction) against the file's XYZ 88 soundings decoded here from the bytes with the
datagram layout written out naively (not the reader's), the chords against the 78 datagram's
travel times, dual-RX heads merged, and damaged files refused in one line or read up to the
damage. (The two files hold 5 and 10 pings: too few for `run`'s online map to start, so the
replay of an imported log is the XTF's, tests/replay/test_multibeam_real.py.)"""

from __future__ import annotations

import datetime
import math
import random
import shutil
import struct
import sys
from pathlib import Path

import numpy as np
import pytest
from pyproj import Transformer

from seaspline.errors import MultibeamError
from seaspline.io.dive import read_dive
from seaspline.io.kongsberg_all import INSTALL_HINT
from seaspline.io.multibeam import import_multibeam
from seaspline.reliability.cli_check import check_cli
from seaspline.reliability.mutate import flip_bits, insert_garbage, truncate
from seaspline.reliability.outcome import check_call

pytest.importorskip(
    "themachinethatgoesping.echosounders", reason=f"the .all reader is not installed: {INSTALL_HINT}"
)

DATA = Path(__file__).resolve().parents[1] / "data" / "kongsberg"
BELGICA = DATA / "0077_20221109_123655_Belgica.all"
EM710 = DATA / "em710_he_-3092155654265012286.all"
#: XYZ 88's beam entry (EM Series Datagram Formats): depth z, acrosstrack y, alongtrack x
#: (float32 m), window length u16, quality u8, incidence adjustment i8, detection info u8
#: (bit 7: invalid), cleaning i8, reflectivity i16.
BEAM = np.dtype(
    [
        ("z", "<f4"),
        ("y", "<f4"),
        ("x", "<f4"),
        ("window", "<u2"),
        ("quality", "u1"),
        ("incidence", "i1"),
        ("info", "u1"),
        ("cleaning", "i1"),
        ("reflectivity", "<i2"),
    ]
)


def _xyz88(path: Path) -> dict[float, list[tuple[float, float, np.ndarray]]]:
    """Per ping time (Unix s), each head's (heading deg, transducer depth m, beams), from the
    bytes: after the u32 length, STX, 'X', model u16, date u32 (YYYYMMDD), ms since midnight
    u32, counter u16, serial u16, heading u16 (0.01 deg), sound speed u16, transducer depth
    f32, beams u16, valid u16, sampling f32, scanning u8, 3 spare; the beams at byte 40."""
    data, off = path.read_bytes(), 0
    out: dict[float, list[tuple[float, float, np.ndarray]]] = {}
    while off + 4 <= len(data):
        (size,) = struct.unpack_from("<I", data, off)
        if data[off + 5] == 0x58:
            _, date, ms, _, _, heading, _, depth, n_beams = struct.unpack_from("<HIIHHHHfH", data, off + 6)
            day = datetime.datetime.strptime(str(date), "%Y%m%d").replace(tzinfo=datetime.UTC)
            beams = np.frombuffer(data, dtype=BEAM, count=n_beams, offset=off + 40)
            out.setdefault(day.timestamp() + ms / 1000.0, []).append((heading / 100.0, depth, beams))
        off += 4 + size
    return out


@pytest.fixture(scope="module")
def belgica(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("all") / "dive"
    import_multibeam(BELGICA, out)
    return out


def test_all_rays_are_the_files_soundings_within_its_precision(belgica: Path) -> None:
    """Each ray's end is the XYZ 88 sounding: the navigated point (samples.csv) plus along and
    across track turned by the datagram's heading and the grid convergence, at -(transducer
    depth + depth); float32 in the file, so 1 mm. Both heads of a ping time are in its ping."""
    from themachinethatgoesping.echosounders import kongsbergall

    dive = read_dive(belgica)
    data = dive.sensors[0].data
    assert dive.meta.crs is not None
    decoded = _xyz88(BELGICA)
    times = sorted(decoded)
    assert len(data) == len(times) == 5
    t0 = float(dive.sensors[0].meta.source["t0_unix_s"])
    np.testing.assert_allclose(data.t_s + t0, times, atol=1e-6)
    # The navigated point: the reader's position at the ping, projected here.
    handler = kongsbergall.KongsbergAllFileHandler([str(BELGICA)], show_progress=False)
    nav = {float(p.get_timestamp()): p.get_sensor_data_latlon() for p in handler.get_pings()}
    tr = Transformer.from_crs("EPSG:4326", dive.meta.crs, always_xy=True)
    for i, t in enumerate(times):
        e0, n0 = tr.transform(nav[t].longitude, nav[t].latitude)
        e1, n1 = tr.transform(nav[t].longitude, nav[t].latitude + 1e-4)
        conv = math.degrees(math.atan2(e1 - e0, n1 - n0))
        assert abs(dive.samples.east_m[i] - e0) < 1e-6 and abs(dive.samples.north_m[i] - n0) < 1e-6
        want = []
        for heading, depth, beams in decoded[t]:
            ok = (beams["info"] & 0x80) == 0
            h = math.radians(heading + conv)
            x, y, z = (beams[c][ok].astype(float) for c in ("x", "y", "z"))
            want.append(
                np.column_stack(
                    [
                        e0 + x * math.sin(h) + y * math.cos(h),
                        n0 + x * math.cos(h) - y * math.sin(h),
                        -(depth + z),
                    ]
                )
            )
        expected = np.concatenate(want)
        got = data.points_m()[i]
        got = got[np.isfinite(got).all(axis=1)]
        assert len(got) == len(expected), (i, len(got), len(expected))
        # Heads may be listed in another order: every sounding's nearest ray end.
        gap = np.linalg.norm(expected[:, None, :] - got[None, :, :], axis=-1).min(axis=1)
        assert gap.max() < 1e-3, (i, gap.max())
    assert data.ranges_m.shape[1] == 512  # two 256-beam heads side by side
    assert dive.sensors[0].meta.source["heads_per_ping"] == 2


@pytest.mark.parametrize("path", [BELGICA, EM710], ids=["em2040", "em710"])
def test_all_chords_agree_with_the_sonars_travel_times(path: Path, tmp_path: Path) -> None:
    """The chord from the transducer to each sounding against half the 78 datagram's two-way
    travel time times the sound speed at the transducer (a bent ray is a little longer than
    its chord): measured 2026-12-25 -0.15 % median, 1.29 % p95 (EM2040, 15 m of water) and
    -0.08 %, 0.14 % (EM710). A wrong lever arm or transducer depth moves these by metres."""
    summary = import_multibeam(path, tmp_path / "d")
    check = read_dive(tmp_path / "d").sensors[0].meta.source["travel_time_check"]
    assert check["beams"] == summary.soundings, check
    assert abs(check["rel_median"]) < 0.005 and check["rel_abs_p95"] < 0.02, check
    assert any("travel-time check" in line for line in summary.lines())


def test_damaged_all_files_give_one_clear_error_or_import_the_pings_before(tmp_path: Path) -> None:
    """Seeded damage (truncation, bit flips, inserted garbage), each in a process of its own
    under the outcome rule (a clear error naming the file, or an import); then the command
    line's one line for a file that is not one and a datagram whose checksum fails."""
    data = BELGICA.read_bytes()
    rng = random.Random(47)
    kinds: dict[str, int] = {}
    for i in range(12):
        damage = (truncate, flip_bits, insert_garbage)[i % 3]
        case = tmp_path / f"case{i}.all"
        case.write_bytes(damage(data, rng))
        out = tmp_path / f"out{i}"

        def one(c: Path = case, o: Path = out) -> object:
            return import_multibeam(c, o)

        got = check_call(one, (str(case),), timeout_s=30)
        assert got.kind in ("ok", "error"), (damage.__name__, got)
        kinds[got.kind] = kinds.get(got.kind, 0) + 1
        shutil.rmtree(out, ignore_errors=True)
    assert sum(kinds.values()) == 12, kinds
    garbage = tmp_path / "garbage.all"
    garbage.write_bytes(b"\x10\x00\x00\x00" + bytes(range(60)))
    o1 = tmp_path / "o1"
    got = check_cli(["import", "multibeam", str(garbage), "--out", str(o1)], o1, (str(garbage),))
    assert got.kind == "error" and "not a multibeam log seaspline reads" in got.detail, got
    # A flipped byte inside the third datagram: the checksum catches it, the two before are
    # not pings, so nothing is imported and the line says why.
    starts = [0]
    while len(starts) < 4:
        starts.append(starts[-1] + 4 + struct.unpack_from("<I", data, starts[-1])[0])
    bad = bytearray(data)
    bad[starts[2] + 20] ^= 0x01
    flipped = tmp_path / "flipped.all"
    flipped.write_bytes(bytes(bad))
    o2 = tmp_path / "o2"
    got = check_cli(["import", "multibeam", str(flipped), "--out", str(o2)], o2, (str(flipped),))
    assert got.kind == "error" and "fails its checksum" in got.detail, got
    # Cut late: the pings before the cut are imported and the summary says where it stopped.
    cut = tmp_path / "cut.all"
    cut.write_bytes(data[: int(len(data) * 0.8)])
    summary = import_multibeam(cut, tmp_path / "late")
    assert 1 <= summary.pings <= 5 and any("damaged:" in line for line in summary.lines())


def test_without_the_reader_the_import_says_how_to_install_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "themachinethatgoesping.echosounders", None)
    with pytest.raises(MultibeamError, match=r"pip install --no-deps themachinethatgoesping==0\.35\.1 tqdm"):
        import_multibeam(BELGICA, tmp_path / "d")
    assert not (tmp_path / "d").exists()
