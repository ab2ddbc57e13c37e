"""An output folder is written whole, so `--out` may only replace an earlier output of the same
kind: never the command's input, a folder holding it, a file, or a folder of another kind. Each
refusal comes before any work, names the folder, and leaves it as it was."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from seaspline.cli import main
from seaspline.errors import OutputFolderError
from seaspline.io.output_folder import check_output_folder, folder_kind


def _digest(folder: Path) -> dict[str, str]:
    """Every file below ``folder`` (relative path) -> the SHA-1 of its bytes."""
    return {
        str(p.relative_to(folder)): hashlib.sha1(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def dive_and_result(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("out")
    dive, result = root / "dive", root / "result"
    args = ["simulate", "--site", "clam-field-south", "--duration-s", "40", "--out", str(dive)]
    assert main(args) == 0
    assert main(["run", str(dive), "--out", str(result), "--cp-per-km", "30"]) == 0
    return dive, result


def _refused(argv: list[str], capsys: pytest.CaptureFixture[str], *words: str) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "error: --out" in err and all(w in err for w in words), err
    assert len(err.strip().splitlines()) == 1, err
    return err


def test_a_run_into_its_own_dive_is_refused_and_the_dive_is_kept(
    dive_and_result: tuple[Path, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    dive, _ = dive_and_result
    before = _digest(dive)
    _refused(["run", str(dive), "--out", str(dive)], capsys, "is the input", str(dive))
    # A folder that holds the dive would be deleted with it.
    _refused(["run", str(dive), "--out", str(dive.parent)], capsys, "holds the input")
    assert _digest(dive) == before


def test_outputs_of_another_kind_are_refused_and_kept(
    dive_and_result: tuple[Path, Path], capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    dive, result = dive_and_result
    other = tmp_path / "other-dive"
    assert main(["simulate", "--site", "soquel-4", "--duration-s", "10", "--out", str(other)]) == 0
    dive_before, result_before = _digest(other), _digest(result)
    # A run into a dive folder, a simulation and an import into a result folder.
    _refused(["run", str(dive), "--out", str(other)], capsys, "is a dive folder", "dive.json")
    sim = ["simulate", "--site", "soquel-4", "--duration-s", "10", "--out", str(result)]
    _refused(sim, capsys, "is a result folder", "metrics.json")
    log = tmp_path / "log.pd0"
    log.write_bytes(b"\x7f\x7f")  # refused before it is read
    _refused(["import", "pd0", str(log), "--out", str(result)], capsys, "is a result folder")
    assert _digest(other) == dive_before and _digest(result) == result_before


def test_unknown_folders_and_files_are_refused(
    dive_and_result: tuple[Path, Path], capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    dive, _ = dive_and_result
    notes = tmp_path / "notes"
    notes.mkdir()
    (notes / "cruise-plan.txt").write_text("keep me")
    _refused(["run", str(dive), "--out", str(notes)], capsys, "not a seaspline output", "cruise-plan.txt")
    assert (notes / "cruise-plan.txt").read_text() == "keep me"
    afile = tmp_path / "a-file"
    afile.write_text("x")
    _refused(["run", str(dive), "--out", str(afile)], capsys, "is a file")
    assert afile.read_text() == "x"


def test_an_earlier_output_of_the_same_kind_is_replaced_whole(
    dive_and_result: tuple[Path, Path], tmp_path: Path
) -> None:
    dive, _ = dive_and_result
    again = tmp_path / "sim"
    assert main(["simulate", "--site", "soquel-4", "--duration-s", "10", "--out", str(again)]) == 0
    (again / "stale.txt").write_text("from an earlier dive")
    sim = ["simulate", "--site", "soquel-4", "--duration-s", "12", "--out", str(again), "--overwrite"]
    assert main(sim) == 0
    assert not (again / "stale.txt").exists()  # replaced, not mixed
    assert (again / "truth" / "truth.json").is_file() and folder_kind(again) == "dive"
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / ".hidden").write_text("")
    assert check_output_folder(empty, "result", (dive,)) == empty
    assert check_output_folder(tmp_path / "missing", "survey") == tmp_path / "missing"
    with pytest.raises(OutputFolderError, match="is a dive folder"):
        check_output_folder(again, "survey")


def _recording(folder: Path) -> Path:
    """A live recording as `seaspline live --record` leaves it: dive.json and samples.csv, the
    raw DVL and MAVLink streams, the commands."""
    from seaspline.io.waterlinked import A50_BEAMS
    from seaspline.live.recorder import DiveRecorder, RawRecorder

    rec, raw = DiveRecorder(folder, A50_BEAMS, rate_hz=4.0), RawRecorder(folder / "raw" / "dvl.jsonl")
    for i in range(3):
        raw.write(float(i), b'{"type": "velocity"}')
        rec.ping(0.25 * i, (0.0, 0.0, -30.0), (0.0, 0.0, 0.0), [20.0] * 4, 19.0, float(i), float(i))
        rec.command(0.25 * i, 0.0, -90.0, False, "not armed")
    rec.close()
    raw.close()
    (folder / "raw" / "mavlink.tlog").write_bytes(b"\xfd\x09")
    assert folder_kind(folder) == "dive"
    return folder


def test_an_existing_dive_needs_overwrite_and_a_recording_is_never_replaced(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    log, bag = tmp_path / "log.pd0", tmp_path / "dive.bag"
    log.write_bytes(b"\x7f\x7f")  # refused before either is read
    bag.write_bytes(b"#ROSBAG V2.0\n")
    dive = tmp_path / "dive"
    assert main(["simulate", "--site", "soquel-4", "--duration-s", "10", "--out", str(dive)]) == 0
    recording = _recording(tmp_path / "recording")
    writers = {
        "simulate": ["simulate", "--site", "soquel-4", "--duration-s", "10"],
        "import pd0": ["import", "pd0", str(log)],
        "import rosbag": ["import", "rosbag", str(bag), "--assume-heading-deg", "0"],
    }
    dive_before, recording_before = _digest(dive), _digest(recording)
    assert {"raw/dvl.jsonl", "raw/mavlink.tlog", "live_commands.csv"} <= set(recording_before)
    for argv in writers.values():
        _refused([*argv, "--out", str(dive)], capsys, "is an existing dive", "--overwrite")
        for extra in ([], ["--overwrite"]):
            err = _refused([*argv, "--out", str(recording), *extra], capsys, "is a live recording")
            assert "raw, live_commands.csv" in err
    assert _digest(dive) == dive_before and _digest(recording) == recording_before
    # With --overwrite an ordinary dive is replaced (a longer simulation: more samples).
    rows = len((dive / "samples.csv").read_text().splitlines())
    assert main([*writers["simulate"][:-1], "20", "--out", str(dive), "--overwrite"]) == 0
    assert len((dive / "samples.csv").read_text().splitlines()) > rows


def test_out_dot_and_hidden_folders(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    # `--out .` names the working folder: written whole like any other (its parent is elsewhere).
    here = tmp_path / "here"
    here.mkdir()
    monkeypatch.chdir(here)
    assert main(["simulate", "--site", "soquel-4", "--duration-s", "10", "--out", "."]) == 0
    assert folder_kind(here) == "dive" and not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    # A folder holding only a hidden folder (a git checkout) is not empty; a hidden file is.
    repo = tmp_path / "repo"
    (repo / ".git" / "objects").mkdir(parents=True)
    with pytest.raises(OutputFolderError, match=r"not a seaspline output \(.git\)"):
        check_output_folder(repo, "dive")
    (repo / ".git" / "objects").rmdir()
    (repo / ".git").rmdir()
    (repo / ".DS_Store").write_text("")
    assert check_output_folder(repo, "dive") == repo
