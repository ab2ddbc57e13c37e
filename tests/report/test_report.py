"""The report: self-contained HTML that renders in headless Chromium (Debian's package)."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from seaspline.io.dive import read_dive
from seaspline.replay.pipeline import RunConfig, run_dive
from seaspline.replay.results import write_result
from seaspline.report.html import write_report
from seaspline.sim import SimConfig, simulate_dive


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("report")
    dive = read_dive(
        simulate_dive(SimConfig(site="clam-field-south", duration_s=90.0, seed=2), root / "dive")
    )
    for init in ("dem", "online"):
        write_result(root / init, dive, run_dive(dive, RunConfig(init=init, cp_per_km=30.0)))
    return write_report([root / "dem", root / "online"], root / "out")


def test_report_is_self_contained(report: Path) -> None:
    text = report.read_text()
    assert not re.search(r"<script[^>]+src=[\"']https?:", text), "no CDN scripts"
    assert text.count("data:image/png;base64,") >= 6
    assert "plotly" in text and "surface3d" in text
    for name in (
        "fig7_trajectory.png",
        "fig8_initial.png",
        "fig9_updated.png",
        "fig11_projection.png",
        "fig12_heading.png",
        "perpendicularity.png",
    ):
        assert (report.parent / name).stat().st_size > 10_000


def test_what_the_figures_draw_shows_the_track_and_the_spline(report: Path) -> None:
    from matplotlib.lines import Line2D

    from seaspline.report.html import TRACK_MARGIN_FRACTION, TRACK_MARGIN_MIN_M, load_result, plots

    root = report.parent.parent
    results = [load_result(root / "dem"), load_result(root / "online")]
    drawn = {p.name: p.figure for p in plots(results)}
    try:
        # The spline's error line lies above the DVL-local dots (which once hid it).
        ax = drawn["perpendicularity.png"].axes[0]
        lines = {str(line.get_label()): line for line in ax.get_lines()}
        dots = lines["DVL-local"]
        splines = [line for label, line in lines.items() if label.startswith("spline")]
        assert len(splines) == 2 and all(line.get_zorder() > dots.get_zorder() for line in splines)
        assert "normal" in ax.get_title()
        # The metrics table says what its perpendicularity columns measure.
        assert "the normal of the plane fitted to the true terrain" in report.read_text()
        # The splines are drawn over the track's extent and its margin (not the site box's
        # hundreds of metres): the track spans the axes but for that margin.
        s = results[0].dive.samples
        track = np.array([np.ptp(s.east_m), np.ptp(s.north_m)])
        margin = max(TRACK_MARGIN_MIN_M, TRACK_MARGIN_FRACTION * track.max())
        for name in ("fig8_initial.png", "fig9_updated.png"):
            for ax3 in drawn[name].axes:
                (x0, x1), (y0, y1) = ax3.get_xlim(), ax3.get_ylim()
                assert x0 <= s.east_m.min() and s.east_m.max() <= x1, (name, x0, x1)
                assert y0 <= s.north_m.min() and s.north_m.max() <= y1, (name, y0, y1)
                np.testing.assert_array_less([x1 - x0, y1 - y0], track + 2 * margin + 1.0)
        # B against its truth: the dashed line is the navigation error less the DEM's
        # misregistration (truth.json), computed here from the files.
        import json

        from seaspline.replay.metrics import read_truth_samples

        truth_dir = results[0].dive.path / "truth"
        ts = read_truth_samples(truth_dir)
        offset = json.loads((truth_dir / "truth.json").read_text())["dem_offset_m"]
        ax_east = drawn["bias.png"].axes[0]
        (truth_line,) = [a for a in ax_east.get_lines() if a.get_label() == "truth"]
        drawn_east = np.asarray(truth_line.get_ydata(), dtype=float)
        np.testing.assert_allclose(drawn_east, s.east_m - ts["east_m"] - offset[0], atol=1e-9)
        assert "passes disagree at crossings" in report.read_text()
        for ax3 in drawn["fig9_updated.png"].axes:
            (track_line,) = [
                a for a in ax3.get_lines() if isinstance(a, Line2D) and a.get_label() == "vehicle track"
            ]
            # Drawn over the surface, not depth-sorted behind it.
            assert not getattr(ax3, "computed_zorder", True)
            assert all(track_line.get_zorder() > c.get_zorder() for c in ax3.collections)
    finally:
        import matplotlib.pyplot as plt

        for fig in drawn.values():
            plt.close(fig)


def test_results_of_different_dives_are_refused_before_anything_is_written(
    report: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from seaspline.cli import main

    root = report.parent.parent
    other = tmp_path / "other-dive"
    assert main(["simulate", "--site", "soquel-4", "--duration-s", "30", "--out", str(other)]) == 0
    assert main(["run", str(other), "--out", str(tmp_path / "other"), "--cp-per-km", "30"]) == 0
    capsys.readouterr()
    out = tmp_path / "report"
    assert main(["report", str(root / "dem"), str(tmp_path / "other"), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "results of different dives" in err, err
    assert str(root / "dive") in err and str(other) in err
    assert not out.exists()  # nothing drawn into it, nothing half-written
    # Into a result folder (the default --out): no PNG beside it.
    before = sorted(p.name for p in (tmp_path / "other").iterdir())
    assert main(["report", str(tmp_path / "other"), str(root / "dem")]) == 2
    assert sorted(p.name for p in (tmp_path / "other").iterdir()) == before
    # Results of a dive and of its copy are of one dive (the samples' digest in run.json).
    copy = tmp_path / "copy-dive"
    shutil.copytree(other, copy)
    assert main(["run", str(copy), "--out", str(tmp_path / "copy"), "--cp-per-km", "30"]) == 0
    both = ["report", str(tmp_path / "other"), str(tmp_path / "copy"), "--out", str(tmp_path / "both")]
    assert main(both) == 0 and (tmp_path / "both" / "report.html").is_file()
    # A result whose dive was replaced since the run no longer matches it: by a shorter dive,
    # or by another of the same length (another seed: the same times, other positions).
    for argv in (["--duration-s", "20"], ["--duration-s", "30", "--seed", "7"]):
        sim = ["simulate", "--site", "soquel-4", *argv, "--out", str(other), "--overwrite"]
        assert main(sim) == 0
        capsys.readouterr()
        assert main(["report", str(tmp_path / "other"), "--out", str(out)]) == 2
        assert "the dive has changed since the run" in capsys.readouterr().err and not out.exists()


CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
    "--virtual-time-budget=10000",
]


@pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed (.ci/run installs it)")
def test_report_renders_in_headless_chromium(report: Path, tmp_path: Path) -> None:
    assert CHROMIUM is not None
    url = report.resolve().as_uri()
    shot = tmp_path / "shot.png"
    p = subprocess.run(
        [
            CHROMIUM,
            *FLAGS,
            f"--user-data-dir={tmp_path / 'profile'}",
            "--window-size=1200,900",
            f"--screenshot={shot}",
            "--enable-logging=stderr",
            "--v=0",
            url,
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    console = [line for line in p.stderr.splitlines() if "CONSOLE" in line]
    errors = [line for line in console if re.search(r"error|uncaught", line, re.I)]
    assert not errors, errors
    dom = subprocess.run(
        [CHROMIUM, *FLAGS, f"--user-data-dir={tmp_path / 'profile2'}", "--dump-dom", url],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    ).stdout
    # plotly drew its WebGL scene into the 3-D div.
    div = dom[dom.index('id="surface3d"') :]
    assert "<canvas" in div[:200_000] and "gl-container" in div[:200_000]
    import matplotlib.image as mpimg

    img = mpimg.imread(shot)[..., :3]
    assert img.std() > 0.05, "blank screenshot"
    # The 3-D scene sits below the metrics table: its rows must hold many distinct colours.
    lower = (img[450:, :, :] * 255).astype(int)
    colours = np.unique(lower.reshape(-1, 3) // 4, axis=0)
    assert len(colours) > 200, f"only {len(colours)} colours: the 3-D canvas looks blank"
