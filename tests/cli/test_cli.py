"""The command line: --help teaches, bad input is one line and exit 2, never a traceback."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from seaspline.cli import main


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "seaspline.cli", *args], capture_output=True, text=True, check=False
    )


@pytest.mark.parametrize("cmd", ["sites", "simulate", "run", "report", "demo", "import", "survey"])
def test_every_command_has_help_with_an_example(cmd: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as e:
        main([cmd, "--help"])
    assert e.value.code == 0
    assert "example:" in capsys.readouterr().out


def test_sites_lists_both(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sites"]) == 0
    out = capsys.readouterr().out
    assert "clam-field-south" in out and "soquel-4" in out


@pytest.mark.parametrize(
    "args,message",
    [
        (["run", "no/such/dive", "--out", "x"], "not a dive folder"),
        (["simulate", "--site", "atlantis", "--out", "x"], "unknown site 'atlantis'"),
        (["report", "no/such/result"], "not a result folder"),
        (
            ["simulate", "--site", "soquel-4", "--out", "x", "--duration-s", "-5"],
            "--duration-s must be positive",
        ),
        (["survey", "--out", "x", "--hfov-deg", "200"], "--hfov-deg must be in [1, 150] deg, got 200.0"),
        # The terrain would replace the site unsaid: both is an error, as for simulate.
        (["survey", "--site", "rocky-reef", "--terrain", "t.tif", "--out", "x"], "not both"),
        (["sim-vehicle", "--site", "rocky-reef", "--terrain", "t.tif"], "not both"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(args: list[str], message: str, tmp_path: Path) -> None:
    p = subprocess.run(
        [sys.executable, "-m", "seaspline.cli", *args],
        capture_output=True,
        text=True,
        check=False,
        cwd=tmp_path,
    )
    assert p.returncode == 2
    assert "Traceback" not in p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], p.stderr


def test_simulate_run_report_end_to_end(tmp_path: Path) -> None:
    assert (
        main(["simulate", "--site", "clam-field-south", "--out", str(tmp_path / "d"), "--duration-s", "60"])
        == 0
    )
    assert main(["run", str(tmp_path / "d"), "--out", str(tmp_path / "r"), "--init", "online"]) == 0
    assert main(["report", str(tmp_path / "r")]) == 0
    assert (tmp_path / "r" / "report.html").exists()
    # Settings by name reach the filter (run.json records them); bad ones are refused.
    d, r2 = str(tmp_path / "d"), str(tmp_path / "r2")
    assert (
        main(["run", d, "--out", r2, "--init", "online", "--set", "relock_pings=0", "--set", "sigma_z_m=4"])
        == 0
    )
    run = json.loads((tmp_path / "r2" / "run.json").read_text())
    assert run["config"]["filter_overrides"] == {"relock_pings": 0, "sigma_z_m": 4.0}
    assert run["filter"]["relock_pings"] == 0 and run["filter"]["sigma_z_m"] == 4.0
    # The other settings are the online initialisation's defaults.
    assert run["filter"]["sigma_bias_m"] == 0.05 and run["filter"]["position_sigma_m"] == 0.3
    assert main(["run", d, "--out", r2, "--set", "sigma_z=4"]) == 2
    # --init auto (the default): the DEM where the dive has one, else online.
    assert main(["run", d, "--out", str(tmp_path / "r3"), "--cp-per-km", "30"]) == 0
    assert json.loads((tmp_path / "r3" / "metrics.json").read_text())["init"] == "dem"
    # --no-relief-memory: the prediction is the surface's, the commands are the same.
    assert main(["run", d, "--out", str(tmp_path / "r6"), "--cp-per-km", "30", "--no-relief-memory"]) == 0
    on, off = (json.loads((tmp_path / r / "metrics.json").read_text()) for r in ("r3", "r6"))
    assert on["relief_memory"]["on"] and not off["relief_memory"]["on"]
    assert off["relief_memory"]["share_corrected"] == 0.0 and on["relief_memory"]["share_corrected"] > 0.9
    assert (
        off["prediction"]["spline"]
        == off["prediction"]["spline_surface"]
        == on["prediction"]["spline_surface"]
    )
    assert (tmp_path / "r3" / "commands.csv").read_bytes() == (tmp_path / "r6" / "commands.csv").read_bytes()
    (tmp_path / "d" / "dem.tif").rename(tmp_path / "elsewhere.tif")
    assert main(["run", d, "--out", str(tmp_path / "r4"), "--cp-per-km", "30"]) == 0
    assert json.loads((tmp_path / "r4" / "metrics.json").read_text())["init"] == "online"
    assert main(["run", d, "--out", str(tmp_path / "r5"), "--init", "dem", "--cp-per-km", "30"]) == 2
    assert main(["run", d, "--out", r2, "--set", "gate_chi2=-1"]) == 2
    assert main(["run", d, "--out", r2, "--set", "relock_pings=2.5"]) == 2


def test_survey_writes_images_metrics_and_the_comparison(tmp_path: Path) -> None:
    import json

    assert (
        main(
            [
                "survey",
                "--site",
                "clam-field-south",
                "--controller",
                "spline",
                "--out",
                str(tmp_path),
                "--duration-s",
                "20",
                "--camera",
                "96x64",
                "--hfov-deg",
                "75",
            ]
        )
        == 0
    )
    from matplotlib.image import imread

    m = json.loads((tmp_path / "spline" / "metrics.json").read_text())
    for key in (
        "captured_images",
        "incidence_deg_median",
        "incidence_deg_p95",
        "heading_error_rms_deg",
        "heading_rate_rms_deg_s",
        "coverage_m2",
    ):
        assert key in m
    images = sorted((tmp_path / "spline" / "images").glob("*.png"))
    assert m["captured_images"] == len(images) > 0
    assert imread(images[0]).shape[:2] == (64, 96)
    assert (m["camera_width_px"], m["camera_height_px"], m["camera_hfov_deg"]) == (96, 64, 75.0)
    assert (tmp_path / "survey.html").exists()


def test_a_camera_size_that_is_not_width_x_height_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    for text in ("160", "10x10", "160x120x3", "widexhigh"):
        with pytest.raises(SystemExit) as exit_:
            main(["survey", "--out", "x", "--camera", text])
        assert exit_.value.code == 2
        err = capsys.readouterr().err
        assert f"argument --camera: expected WIDTHxHEIGHT in pixels (16-4096 each), got '{text}'" in err


def test_replay_in_a_worker_process_equals_the_replay_here(tmp_path: Path) -> None:
    # The demo replays the online initialisation in a spawned process: same bytes out.
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from seaspline.choices import Init
    from seaspline.demo import replay_to_folder

    assert (
        main(["simulate", "--site", "clam-field-south", "--out", str(tmp_path / "d"), "--duration-s", "60"])
        == 0
    )
    init: Init = "online"
    args = (tmp_path / "d", init, 30.0)
    with ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn")) as pool:
        there = pool.submit(replay_to_folder, *args, tmp_path / "there").result()
    here = replay_to_folder(*args, tmp_path / "here")
    there.pop("latency_ms"), here.pop("latency_ms")
    assert there == here
    for name in ("commands.csv", "map.npz"):
        assert (tmp_path / "there" / name).read_bytes() == (tmp_path / "here" / name).read_bytes()


def test_seasplines_own_warnings_are_one_line_like_the_errors(tmp_path: Path) -> None:
    dive = tmp_path / "d"
    assert main(["simulate", "--site", "clam-field-south", "--out", str(dive), "--duration-s", "20"]) == 0
    with (dive / "samples.csv").open("a") as f:
        f.write("123.0,1.0,2")  # a recording killed mid-row
    proc = run("run", str(dive), "--out", str(tmp_path / "r"), "--cp-per-km", "30")
    assert proc.returncode == 0, proc.stderr
    warned = [line for line in proc.stderr.splitlines() if "warning" in line]
    assert len(warned) == 1 and warned[0].startswith("seaspline run: warning: "), proc.stderr
    assert "cut short" in warned[0] and "dive.py" not in proc.stderr, proc.stderr

    # In process, main() leaves the warnings' format as it found it.
    import warnings

    before = warnings.formatwarning
    assert main(["sites"]) == 0
    assert warnings.formatwarning is before


def test_the_demo_footnote_measures_against_the_true_planes_normal(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import seaspline.demo
    from seaspline.demo import DemoResult

    # The table and its footnote, without the simulation and the replays behind them.
    one = {"cp_per_km": 50.0, "smoothness": {}, "truth": {}}
    fake = DemoResult({"dem": one, "online": one}, tmp_path / "report.html", 10)
    monkeypatch.setattr(seaspline.demo, "run_demo", lambda *args, **kwargs: fake)
    assert main(["demo", "--out", str(tmp_path)]) == 0
    note = [line for line in capsys.readouterr().out.splitlines() if line.startswith("(all angles")]
    assert len(note) == 1 and "normal of the plane fitted to the true terrain" in note[0], note
    assert "terrain's plane" not in note[0]


def test_a_short_demo_is_the_same_demo_cut_short(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``demo --duration-s`` reaches the simulation (the report is the same job's); under a
    minute is refused before anything is written."""
    import seaspline.demo
    from seaspline.demo import DemoResult

    asked: dict[str, object] = {}
    one = {"cp_per_km": 50.0, "smoothness": {}, "truth": {}}

    def fake(*args: object, **kwargs: object) -> DemoResult:
        asked.update(kwargs)
        return DemoResult({"dem": one, "online": one}, tmp_path / "report.html", 10)

    monkeypatch.setattr(seaspline.demo, "run_demo", fake)
    assert main(["demo", "--out", str(tmp_path / "a")]) == 0
    assert asked["duration_s"] == 1800.0
    assert main(["demo", "--out", str(tmp_path / "b"), "--duration-s", "300"]) == 0
    assert asked["duration_s"] == 300.0
    asked.clear()
    assert main(["demo", "--out", str(tmp_path / "c"), "--duration-s", "30"]) == 2
    assert not asked and "at least 60 s" in capsys.readouterr().err
    assert not (tmp_path / "c").exists()
