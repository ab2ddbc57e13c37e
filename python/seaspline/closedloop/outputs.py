"""Outputs of ``seaspline survey``: captured images with metadata, metrics, and figures
(image strip as paper fig. 15, coverage map, heading tracking as fig. 14), plus one HTML
page comparing the controllers side by side."""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from seaspline.closedloop.camera import Capture
from seaspline.io.atomic import atomic_open, atomic_path
from seaspline.io.dive import write_columns

METRIC_KEYS = (
    "captured_images",
    "incidence_deg_median",
    "incidence_deg_p95",
    "heading_error_rms_deg",
    "heading_rate_rms_deg_s",
    "thruster_effort_rms_nm",
    "coverage_m2",
    "distortion_median",
)


def _png(fig: Any, path: Path) -> Path:
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def write_controller(out: Path, result: dict[str, Any]) -> dict[str, Any]:
    """Images, ``images.csv``, ``metrics.json`` and figures for one controller's run."""
    out.mkdir(parents=True, exist_ok=True)
    caps: list[Capture] = result["captures"]
    (out / "images").mkdir(exist_ok=True)
    for k, c in enumerate(caps):
        with atomic_path(out / "images" / f"img_{k:04d}.png", suffix=".png") as tmp:
            plt.imsave(tmp, np.nan_to_num(c.image, nan=0.0), cmap="gray", vmin=0.0, vmax=1.0)
    fp = np.array([c.footprint_m for c in caps]).reshape(-1, 12) if caps else np.zeros((0, 12))
    cols: dict[str, Any] = {
        "t_s": np.array([c.t_s for c in caps]),
        "east_m": np.array([c.position_m[0] for c in caps]),
        "north_m": np.array([c.position_m[1] for c in caps]),
        "up_m": np.array([c.position_m[2] for c in caps]),
        "heading_deg": np.array([c.heading_deg for c in caps]),
        "tilt_deg": np.array([c.tilt_deg for c in caps]),
        "incidence_deg": np.array([c.incidence_deg for c in caps]),
        "distortion": np.array([c.distortion for c in caps]),
    }
    for i, corner in enumerate(("tl", "tr", "br", "bl")):
        for j, axis in enumerate(("east_m", "north_m", "up_m")):
            cols[f"footprint_{corner}_{axis}"] = fp[:, 3 * i + j]
    write_columns(out / "images.csv", cols)
    m = result["metrics"]
    with atomic_open(out / "metrics.json") as f:
        json.dump(
            {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in m.items()},
            f,
            indent=2,
        )
        f.write("\n")
    # Fig. 15: captured images laid out by their footprints (axis-aligned extents).
    fig, ax = plt.subplots(figsize=(7, 6))
    for c in caps:
        xy = c.footprint_m[:, :2]
        if np.isfinite(xy).all():
            ax.imshow(
                np.nan_to_num(c.image),
                cmap="gray",
                vmin=0,
                vmax=1,
                alpha=0.9,
                extent=(xy[:, 0].min(), xy[:, 0].max(), xy[:, 1].min(), xy[:, 1].max()),
            )
            ax.plot(*np.vstack([xy, xy[:1]]).T, "r-", lw=0.5)
    s = result["series"]
    ax.set(xlabel="east (m)", ylabel="north (m)", title=f"Captured images ({m['controller']}; paper fig. 15)")
    ax.set_aspect("equal")
    ax.autoscale()
    _png(fig, out / "image_strip.png")
    _png(
        heading_figure(s["t_s"], s["heading_deg"], s["command_deg"], str(m["controller"])),
        out / "heading.png",
    )
    return dict(m)


def heading_figure(t_s: Any, heading_deg: Any, command_deg: Any, controller: str) -> Figure:
    """Fig. 14: the vehicle's and the commanded heading over time, unwrapped (no 360 deg jumps
    through north, so the curves may leave [0, 360); the axis says so and marks north at
    every multiple of 360).

    Parameters
    ----------
    t_s, heading_deg, command_deg : array_like, shape (n,)
        Times (s), the vehicle's heading and the command (deg, compass).
    controller : str
        The controller's name, for the title.
    """
    fig, ax = plt.subplots(figsize=(10, 3))
    # The command is unwrapped onto the heading: the two never sit 360 deg apart.
    heading = np.degrees(np.unwrap(np.radians(np.asarray(heading_deg, dtype=float))))
    command = heading + (np.asarray(command_deg, dtype=float) - heading + 180.0) % 360.0 - 180.0
    ax.plot(t_s, command, "r-", lw=1, label="commanded heading")
    ax.plot(t_s, heading, "k-", lw=0.8, label="vehicle heading")
    both = np.concatenate([heading, command])
    both = both[np.isfinite(both)]
    if both.size:
        for north in np.arange(np.ceil(both.min() / 360.0), np.floor(both.max() / 360.0) + 1) * 360.0:
            ax.axhline(north, color="0.7", lw=0.6, ls=":", zorder=0)
    ax.set(
        xlabel="time (s)",
        ylabel="heading, unwrapped (deg)",
        title=f"Heading loop ({controller}; paper figs. 2 and 14); unwrapped: 360 deg is north again",
    )
    ax.legend(fontsize=8)
    return fig


def write_comparison(out: Path, metrics: dict[str, dict[str, Any]]) -> Path:
    """``survey.html`` and ``survey_metrics.json`` comparing controllers side by side."""
    with atomic_open(out / "survey_metrics.json") as f:
        json.dump(metrics, f, indent=2, default=lambda x: None)
        f.write("\n")
    names = list(metrics)
    head = "<tr><th>metric</th>" + "".join(f"<th>{html.escape(n)}</th>" for n in names) + "</tr>"
    rows = []
    for k in METRIC_KEYS:
        cells = []
        for n in names:
            v = metrics[n].get(k)
            cells.append(f"<td>{v:.2f}</td>" if isinstance(v, float) else f"<td>{v}</td>")
        rows.append(f"<tr><td>{k}</td>{''.join(cells)}</tr>")
    figs = []
    for n in names:
        for fig in ("image_strip.png", "heading.png"):
            p = out / n / fig
            if p.exists():
                b64 = base64.b64encode(p.read_bytes()).decode()
                cap = html.escape(f"{n}: {fig}")
                figs.append(
                    f"<figure><img src='data:image/png;base64,{b64}'><figcaption>{cap}</figcaption></figure>"
                )
    page = (
        f"<!doctype html><html><head><meta charset='utf-8'><title>seaspline survey</title><style>"
        "body{font-family:sans-serif;max-width:1100px;margin:auto}"
        "td,th{border:1px solid #999;padding:3px 8px}"
        "table{border-collapse:collapse}img{max-width:100%}</style></head><body><h1>Closed-loop survey</h1>"
        f"<table>{head}{''.join(rows)}</table>{''.join(figs)}</body></html>"
    )
    with atomic_open(out / "survey.html") as f:
        f.write(page)
    return out / "survey.html"
