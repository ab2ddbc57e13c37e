"""Figures (matplotlib PNGs matching paper figs. 7-13) and one self-contained
``report.html`` (figures embedded, an interactive plotly 3-D surface with the track, the
metrics table; plotly.js is embedded, so it works offline)."""

from __future__ import annotations

import base64
import html
import io
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib
from matplotlib.figure import Figure

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from numpy.typing import NDArray

from seaspline._core import SplineSurface
from seaspline.errors import ReportError
from seaspline.io.atomic import atomic_open, atomic_path
from seaspline.io.dem import read_dem
from seaspline.io.dive import Dive, Samples, read_columns, read_dive
from seaspline.io.truth import usable_truth
from seaspline.replay.metrics import (
    PERPENDICULARITY_NOTE,
    angle_deg,
    dem_bias_truth_m,
    read_truth_samples,
    spline_heights,
    truth_normals,
)

F64 = NDArray[np.float64]


@dataclass
class LoadedResult:
    path: Path
    init: str
    dive: Dive
    commands: dict[str, dict[str, F64]]
    surface: SplineSurface
    initial: SplineSurface | None
    metrics: dict[str, Any]
    #: run.json ``dive_samples_sha256``: the replayed samples' digest (None: a result written
    #: before 2026-12-24, without it).
    dive_sha256: str | None = None


def load_result(path: Path) -> LoadedResult:
    """Read a result folder written by ``seaspline run``."""
    need = ["commands.csv", "dvl_commands.csv", "map.npz", "metrics.json", "run.json"]
    missing = [n for n in need if not (path / n).exists()]
    if missing:
        raise ReportError(
            f"{path}: not a result folder (missing {', '.join(missing)}); run `seaspline run` first"
        )
    run = json.loads((path / "run.json").read_text())
    dive = read_dive(run["dive"])
    m = np.load(path / "map.npz")
    surface = SplineSurface(m["knots_u"], m["knots_v"], m["control_points"], degree=int(m["degree"]))
    icp = m["initial_control_points"]
    initial = SplineSurface(m["knots_u"], m["knots_v"], icp, degree=int(m["degree"])) if icp.size else None
    cmds = {"spline": read_columns(path / "commands.csv"), "dvl": read_columns(path / "dvl_commands.csv")}
    if (path / "dvl_lowpass_commands.csv").exists():
        cmds["dvl_lowpass"] = read_columns(path / "dvl_lowpass_commands.csv")
    recorded = run.get("dive_samples_sha256")
    return LoadedResult(
        path,
        str(m["init"]),
        dive,
        cmds,
        surface,
        initial,
        json.loads((path / "metrics.json").read_text()),
        recorded if isinstance(recorded, str) else None,
    )


#: The surface figures show the track's extent with a margin on every side of this share of
#: its longer side, and at least TRACK_MARGIN_MIN_M: a map also covers the site box (hundreds
#: of metres), where a short track would be a speck.
TRACK_MARGIN_FRACTION = 0.1
TRACK_MARGIN_MIN_M = 10.0


def track_box(samples: Samples) -> tuple[float, float, float, float] | None:
    """(east0, north0, east1, north1), m: the track's extent with the surface figures'
    margin; None when no position is finite."""
    ok = np.isfinite(samples.east_m) & np.isfinite(samples.north_m)
    if not ok.any():
        return None
    e, n = samples.east_m[ok], samples.north_m[ok]
    margin = max(TRACK_MARGIN_MIN_M, TRACK_MARGIN_FRACTION * max(np.ptp(e), np.ptp(n)))
    return (
        float(e.min() - margin),
        float(n.min() - margin),
        float(e.max() + margin),
        float(n.max() + margin),
    )


def _track_grid(surface: SplineSurface, samples: Samples, n: int = 80) -> tuple[F64, F64, F64]:
    """The surface's heights on an n x n east/north grid over :func:`track_box` (east, north,
    up, each (n, n), m; NaN where the map does not reach), else over its whole domain."""
    box = track_box(samples)
    if box is None:
        return _grid(surface, n)
    ee, nn = np.meshgrid(np.linspace(box[0], box[2], n), np.linspace(box[1], box[3], n))
    up = spline_heights(surface, np.column_stack([ee.ravel(), nn.ravel()])).reshape(n, n)
    if not np.isfinite(up).any():
        return _grid(surface, n)
    return ee, nn, up


def _grid(surface: SplineSurface, n: int = 80) -> tuple[F64, F64, F64]:
    """The surface sampled on an n x n grid over its whole parameter domain (clamped maps use
    [0, 1]; lattice maps their control-point indices)."""
    (u0, u1), (v0, v1) = surface.domain
    uu, vv = np.meshgrid(np.linspace(u0, u1, n), np.linspace(v0, v1, n), indexing="ij")
    p = surface.evaluate(np.column_stack([uu.ravel(), vv.ravel()])).reshape(n, n, 3)
    return p[..., 0], p[..., 1], p[..., 2]


def _break_wraps(h: F64) -> F64:
    """Headings with NaN inserted where they wrap through north, so lines do not jump."""
    out = h.copy()
    jump = np.abs(np.diff(h)) > 180.0
    out[1:][jump] = np.nan
    return out


def _same_samples(a: Dive, b: Dive) -> bool:
    """Whether two dives hold the same samples (a dive and its copy)."""
    sa, sb = a.samples, b.samples
    return len(sa) == len(sb) and all(
        np.array_equal(x, y, equal_nan=True)
        for x, y in ((sa.t_s, sb.t_s), (sa.east_m, sb.east_m), (sa.north_m, sb.north_m))
    )


def check_same_dive(results: list[LoadedResult]) -> None:
    """Raise :class:`~seaspline.errors.ReportError` unless every result is a replay of the
    dive it records (run.json ``dive``, as it is now: the samples' digest
    ``dive_samples_sha256``, or for older results one command row per sample) and all of them
    of one dive (the same digest; for older results the same folder, or folders holding the
    same samples): the figures draw every result against the first one's samples and truth."""
    for r in results:
        n_commands = len(r.commands["spline"]["t_s"])
        changed = (
            r.dive_sha256 != r.dive.samples.sha256()
            if r.dive_sha256 is not None
            else n_commands != len(r.dive.samples)
        )
        if changed:
            raise ReportError(
                f"{r.path}: its dive {r.dive.path} ({len(r.dive.samples)} samples; the result has "
                f"{n_commands} commands) is not the one it replayed: the dive has changed since the "
                "run; run it again"
            )
    r0 = results[0]
    for r in results[1:]:
        if r.dive_sha256 is not None and r0.dive_sha256 is not None:
            same = r.dive_sha256 == r0.dive_sha256
        else:
            same = r.dive.path.resolve() == r0.dive.path.resolve() or _same_samples(r.dive, r0.dive)
        if not same:
            raise ReportError(
                f"{r0.path} and {r.path} are results of different dives ({r0.dive.path}, "
                f"{len(r0.dive.samples)} samples; {r.dive.path}, {len(r.dive.samples)} samples): "
                "a report compares results of one dive; report them one at a time"
            )


@dataclass
class Plot:
    """One figure of the report, drawn but not yet written."""

    caption: str
    name: str  # file name, ``*.png``
    figure: Figure


def render_png(plot: Plot) -> bytes:
    """The plot as PNG bytes (its figure is closed)."""
    buf = io.BytesIO()
    plot.figure.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(plot.figure)
    return buf.getvalue()


def plots(results: list[LoadedResult]) -> list[Plot]:
    """Draw the report's figures (open matplotlib figures; :func:`render_png` writes and closes
    each). ``results`` are of one dive (:func:`check_same_dive`)."""
    figs: list[Plot] = []
    try:
        _draw(results, figs)
    except BaseException:
        for plot in figs:
            plt.close(plot.figure)
        raise
    return figs


def _draw(results: list[LoadedResult], figs: list[Plot]) -> None:
    """Append the report's figures to ``figs``, one by one."""
    r0 = results[0]
    s = r0.dive.samples
    # Fig. 7: trajectory over the a-priori DEM.
    fig, ax = plt.subplots(figsize=(6, 5))
    if r0.dive.dem_path is not None:
        dem = read_dem(r0.dive.dem_path)
        im = ax.pcolormesh(dem.east_m, dem.north_m, dem.up_m, shading="auto", cmap="viridis")
        fig.colorbar(im, ax=ax, label="a-priori DEM elevation (m)")
    ax.plot(s.east_m, s.north_m, "w-", lw=1.2, label="vehicle track (navigation)")
    ax.set(xlabel="east (m)", ylabel="north (m)", title="Trajectory over the a-priori DEM (paper fig. 7)")
    ax.set_aspect("equal")
    ax.legend(loc="lower right")
    figs.append(Plot("Trajectory over the a-priori DEM (fig. 7)", "fig7_trajectory.png", fig))
    # Fig. 8: initial splines; figs. 9-10: updated splines with the track.
    for which, title, name in [
        ("initial", "Initial spline", "fig8_initial"),
        ("final", "Kalman-updated spline", "fig9_updated"),
    ]:
        fig = plt.figure(figsize=(5.5 * len(results), 4.5))
        for k, r in enumerate(results):
            surf = r.initial if which == "initial" else r.surface
            if surf is None:
                continue
            # The track (metres above the surface) is drawn over it, not sorted behind it.
            ax3 = fig.add_subplot(1, len(results), k + 1, projection="3d", computed_zorder=False)
            x, y, z = _track_grid(surf, s)
            ax3.plot_surface(x, y, z, cmap="terrain", linewidth=0, alpha=0.85, zorder=1)
            if which == "final":
                ax3.plot(s.east_m, s.north_m, s.up_m, "b-", lw=1.2, label="vehicle track", zorder=3)
            ax3.set(xlabel="east (m)", ylabel="north (m)", zlabel="up (m)", title=f"{title}: {r.init} init")
            ax3.set_xlim(float(np.nanmin(x)), float(np.nanmax(x)))
            ax3.set_ylim(float(np.nanmin(y)), float(np.nanmax(y)))
        figs.append(Plot(f"{title} (figs. {'8' if which == 'initial' else '9-10'})", f"{name}.png", fig))
    # Fig. 11: vehicle positions projected onto the spline (profile along the track).
    fig, ax = plt.subplots(figsize=(8, 3.5))
    dist = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(s.east_m), np.diff(s.north_m)))])
    step = max(1, len(dist) // 1500)
    proj = r0.surface.project(s.position_m[::step])
    ax.plot(dist[::step], s.up_m[::step], "b.", ms=2, label="vehicle")
    ax.plot(dist[::step], proj.point[:, 2], "g.", ms=2, label="projected onto spline")
    ax.set(
        xlabel="distance along track (m)",
        ylabel="up (m)",
        title=f"Vehicle positions projected onto the spline (fig. 11, {r0.init} init)",
    )
    ax.legend()
    figs.append(Plot("Projection of the vehicle onto the spline (fig. 11)", "fig11_projection.png", fig))
    # Figs. 12-13: heading commands.
    fig, axes = plt.subplots(len(results), 1, figsize=(10, 3.2 * len(results)), squeeze=False)
    for ax, r in zip(axes[:, 0], results, strict=True):
        t = r.commands["spline"]["t_s"]
        ax.plot(t, r.commands["dvl"]["heading_deg"], ".", color="0.6", ms=1.5, label="DVL-local")
        if "dvl_lowpass" in r.commands:
            ax.plot(
                t,
                _break_wraps(r.commands["dvl_lowpass"]["heading_deg"]),
                "-",
                color="orange",
                lw=0.8,
                label="DVL-local low-passed",
            )
        if r.dive.samples.pilot_heading_deg is not None:
            ax.plot(t, _break_wraps(r.dive.samples.pilot_heading_deg), "k-", lw=0.8, label="pilot")
        ax.plot(t, _break_wraps(r.commands["spline"]["heading_deg"]), "r-", lw=1.2, label="spline")
        ax.set(
            ylabel="heading (deg)",
            title=f"Causal heading commands ({r.init} init; figs. 12-13)",
            ylim=(0, 360),
        )
        ax.legend(loc="upper right", fontsize=7, ncol=4)
    axes[-1, 0].set_xlabel("time (s)")
    figs.append(
        Plot("Heading commands: spline vs DVL-local vs pilot (figs. 12-13)", "fig12_heading.png", fig)
    )
    if (r0.path / "ranges.npz").exists():
        z = np.load(r0.path / "ranges.npz")
        # Results written before the relief memory have no surface-alone column.
        panels = [("spline_m", "spline map"), ("spline_surface_m", "map surface alone")]
        panels += [("dvl_local_m", "previous DVL-local plane"), ("flat_m", "flat at last altitude")]
        panels = [(key, label) for key, label in panels if key in z.files]
        fig, axes = plt.subplots(1, len(panels), figsize=(4 * len(panels), 4), sharex=True, sharey=True)
        meas = z["measured_m"].ravel()
        for ax, (key, label) in zip(axes, panels, strict=True):
            pred = z[key].ravel()
            ok = np.isfinite(meas) & np.isfinite(pred)
            ax.plot(meas[ok], pred[ok], ".", ms=1, alpha=0.4)
            hi = float(np.nanpercentile(meas, 99.5)) if ok.any() else 1.0
            ax.plot([0, hi], [0, hi], "k-", lw=0.8)
            err = pred[ok] - meas[ok]
            rms = float(np.sqrt(np.mean(err**2))) if ok.any() else float("nan")
            med = float(np.median(np.abs(err))) if ok.any() else float("nan")
            ax.set(
                title=f"{label}\nRMS {rms:.2f} m, median abs {med:.3f} m",
                xlabel="measured range (m)",
                xlim=(0, hi),
                ylim=(0, hi),
            )
            ax.title.set_fontsize(9)
        axes[0].set_ylabel("predicted before the ping (m)")
        figs.append(Plot("Causal range prediction vs measurement", "prediction.png", fig))
    truth, _ = usable_truth(r0.dive.path, len(r0.dive.samples))
    if truth is not None:
        ts = read_truth_samples(truth)
        nt = truth_normals(truth, np.column_stack([ts["east_m"], ts["north_m"]]), (2.0,))[2.0]
        fig, ax = plt.subplots(figsize=(10, 3.2))
        for r in results:
            c = r.commands["spline"]
            n = np.column_stack([c["normal_east"], c["normal_north"], c["normal_up"]])
            # Above the DVL-local dots, which would otherwise hide it.
            ax.plot(c["t_s"], angle_deg(n, nt), lw=1.0, label=f"spline ({r.init})", zorder=3)
        c = r0.commands["dvl"]
        ax.plot(
            c["t_s"],
            angle_deg(np.column_stack([c["normal_east"], c["normal_north"], c["normal_up"]]), nt),
            ".",
            color="0.6",
            ms=1,
            alpha=0.6,
            label="DVL-local",
            zorder=1,
        )
        ax.set(
            xlabel="time (s)",
            ylabel="error (deg)",
            title="Perpendicularity error: the command's normal vs the true terrain's 2 m plane's normal",
        )
        ax.legend(fontsize=7)
        figs.append(Plot("Perpendicularity error over time", "perpendicularity.png", fig))
        bias_fig = _bias_figure(results, truth, ts)
        if bias_fig is not None:
            figs.append(Plot("The bias B against its truth", "bias.png", bias_fig))


def _bias_figure(results: list[LoadedResult], truth: Path, ts: dict[str, F64]) -> Any:
    """B's east and north per result against its truth (the navigation error less the DEM's
    misregistration with a DEM, zero online), with the registration's 2-sigma band; None when
    no result recorded B (``bias.csv``, since 2026-12-25) or the dive's samples are not the
    truth's."""
    import matplotlib.pyplot as plt

    s = results[0].dive.samples
    if len(ts["t_s"]) != len(s):
        return None
    nav_error = np.column_stack([s.east_m - ts["east_m"], s.north_m - ts["north_m"]])
    loaded = [(r, read_columns(r.path / "bias.csv")) for r in results if (r.path / "bias.csv").exists()]
    if not loaded:
        return None
    fig, axes = plt.subplots(2, 1, figsize=(10, 4.4), sharex=True)
    for r, b in loaded:
        target = dem_bias_truth_m(nav_error, truth) if r.init == "dem" else np.zeros_like(nav_error)
        for ax, axis, cov in zip(axes, ("east", "north"), ("cov_ee_m2", "cov_nn_m2"), strict=True):
            k = 0 if axis == "east" else 1
            est = b[f"bias_{axis}_m"]
            (line,) = ax.plot(b["t_s"], est, lw=1.0, label=f"B ({r.metrics.get('bias_estimator', r.init)})")
            sigma = np.sqrt(b[cov])
            if np.isfinite(sigma).any():
                ax.fill_between(b["t_s"], est - 2 * sigma, est + 2 * sigma, color=line.get_color(), alpha=0.2)
            ax.plot(s.t_s, target[:, k], "k--", lw=0.8, label="truth" if r is loaded[0][0] else None)
            ax.set_ylabel(f"B {axis} (m)")
    axes[0].set_title("B against its truth (band: the registration's 2 sigma)")
    axes[0].legend(fontsize=7)
    axes[1].set_xlabel("time (s)")
    return fig


def _fmt(x: Any) -> str:
    return "-" if x is None else f"{x:.2f}" if isinstance(x, float) else str(x)


def metrics_table(results: list[LoadedResult]) -> str:
    """HTML rows: spline (per init) vs DVL-local vs low-passed vs pilot vs the DEM prior alone
    (rows without values, e.g. the prior of a dive without a DEM, are left out)."""
    rows = []
    names = [
        ("spline", "spline"),
        ("dvl", "DVL-local"),
        ("dvl_lowpass", "DVL-local low-passed"),
        ("pilot", "pilot"),
        # The prior alone: the DEM's planes around the navigated position and its spline.
        ("dem_plane_2m", "DEM plane 2 m (prior)"),
        ("dem_plane_10m", "DEM plane 10 m (prior)"),
        ("prior_spline", "DEM spline (prior)"),
    ]
    for r in results:
        m = r.metrics
        for key, label in names:
            if key != "spline" and r is not results[0]:
                continue
            sm = m["smoothness"].get(key, {})
            perp = m.get("truth", {}).get("perpendicularity_deg", {})
            p2 = perp.get("within_2m", {}).get(key, {})
            p10 = perp.get("within_10m", {}).get(key, {})
            if key not in sm and not p2 and not p10:
                continue
            lab = f"{label} ({r.init} init)" if key == "spline" else label
            rows.append(
                f"<tr><td>{html.escape(lab)}</td><td>{_fmt(sm.get('max_change_5s_deg'))}</td>"
                f"<td>{_fmt(sm.get('p95_change_5s_deg'))}</td><td>{_fmt(p2.get('median'))}</td>"
                f"<td>{_fmt(p2.get('p95'))}</td><td>{_fmt(p10.get('median'))}</td><td>{_fmt(p10.get('p95'))}</td></tr>"
            )
    for r in results:
        c = r.metrics.get("crossings")
        if not c:
            continue
        nav, fixed = c.get("as_navigated") or {}, c.get("with_bias") or {}
        rows.append(
            f"<tr><td>{html.escape(f'passes disagree at crossings, m ({r.init} init)')}</td>"
            f"<td colspan='6'>as navigated: median {_fmt(nav.get('median_m'))}, p95 {_fmt(nav.get('p95_m'))}"
            f" ({nav.get('pairs', 0)} pairs); with B taken out: median {_fmt(fixed.get('median_m'))},"
            f" p95 {_fmt(fixed.get('p95_m'))}</td></tr>"
        )
    head = (
        "<tr><th>command</th><th>max |dheading| in 5 s</th><th>p95 |dheading| in 5 s</th>"
        "<th>perp. 2 m median</th><th>perp. 2 m p95</th>"
        "<th>perp. 10 m median</th><th>perp. 10 m p95</th></tr>"
    )
    return f"<table>{head}{''.join(rows)}</table>"


def surface_html(r: LoadedResult) -> str:
    """Interactive plotly 3-D surface with the track (plotly.js embedded)."""
    import plotly.graph_objects as go

    s = r.dive.samples
    x, y, z = _track_grid(r.surface, s, 60)
    step = max(1, len(s) // 2000)
    fig = go.Figure(
        [
            go.Surface(x=x, y=y, z=z, colorscale="Earth", opacity=0.9, name="spline"),
            go.Scatter3d(
                x=s.east_m[::step],
                y=s.north_m[::step],
                z=s.up_m[::step],
                mode="lines",
                line={"color": "blue", "width": 3},
                name="track",
            ),
        ]
    )
    fig.update_layout(
        title=f"Updated spline and track ({r.init} init)",
        height=600,
        scene={"xaxis_title": "east (m)", "yaxis_title": "north (m)", "zaxis_title": "up (m)"},
    )
    return str(fig.to_html(full_html=False, include_plotlyjs=True, div_id="surface3d"))


def write_report(result_dirs: list[Path], out: Path | None = None) -> Path:
    """Figures and ``report.html`` for one or more result folders (same dive); written into
    ``out`` (default: the first result folder).

    Everything is drawn before anything is written, so results that cannot be reported
    together (:func:`check_same_dive`) or a failing figure leave ``out`` as it was; each file
    is then written atomically, the PNGs first and ``report.html`` last.
    """
    results = [load_result(Path(p)) for p in result_dirs]
    check_same_dive(results)
    out = Path(out) if out is not None else Path(result_dirs[0])
    drawn = plots(results)
    try:
        pngs = [(plot.caption, plot.name, render_png(plot)) for plot in drawn]
    finally:
        for plot in drawn:
            plt.close(plot.figure)
    imgs = []
    for caption, _, png in pngs:
        b64 = base64.b64encode(png).decode()
        imgs.append(
            f"<figure><img alt='{html.escape(caption)}' src='data:image/png;base64,{b64}'>"
            f"<figcaption>{html.escape(caption)}</figcaption></figure>"
        )
    health = []
    for r in results:
        f = r.metrics["filter"]
        lat = r.metrics["latency_ms"]
        health.append(
            f"<li>{html.escape(r.init)} init: NIS mean {_fmt(f['nis_mean'])}, beams used {f['beams_used']}, "
            f"rejected {f['beams_rejected']}, skipped {f['beams_skipped']}, projections not converged "
            f"{f['projections_not_converged']}; step latency p50 {_fmt(lat['p50'])} ms, p99 "
            f"{_fmt(lat['p99'])} ms, max {_fmt(lat['max'])} ms</li>"
        )
    page = f"""<!doctype html><html><head><meta charset="utf-8"><title>seaspline report</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:auto}}table{{border-collapse:collapse}}
td,th{{border:1px solid #999;padding:3px 8px;text-align:right}}td:first-child{{text-align:left}}
img{{max-width:100%}}</style></head><body>
<h1>seaspline report: {html.escape(results[0].dive.meta.site or str(results[0].dive.path))}</h1>
<p>Dive {html.escape(str(results[0].dive.path))}, {len(results[0].dive.samples)} samples.</p>
<h2>Metrics</h2>{metrics_table(results)}
<p>All angles in degrees; {html.escape(PERPENDICULARITY_NOTE)}.</p><ul>{"".join(health)}</ul>
<h2>3-D surface</h2>{surface_html(results[0])}
<h2>Figures</h2>{"".join(imgs)}
</body></html>"""
    out.mkdir(parents=True, exist_ok=True)
    for _, name, png in pngs:
        with atomic_path(out / name, suffix=".png") as tmp:
            tmp.write_bytes(png)
    with atomic_open(out / "report.html") as f:
        f.write(page)
    return out / "report.html"
