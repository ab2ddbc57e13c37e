"""``python -m benches targets RESULT... --out FIG.png``: the perpendicularity targets of
docs/results.md drawn from simulated replays' metrics.json.

Two panels, one column per result folder (its name is the label): the spline command's median
error within 2 m against the DVL-local plane's, the pilot's and the survey-heading bound
(``truth.bounds_deg.at_survey_heading_2m``, docs/decisions/18-what-the-truth-allows.md), and
within 10 m against the pilot's and the prior's (the DEM's own 10 m plane around the navigated
position, metrics.json ``truth.perpendicularity_deg.within_10m.dem_plane_10m``, where the dive has
a DEM). A red marker is a miss: within 2 m above min(DVL-local, pilot), within 10 m above the
pilot or the prior.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any, NamedTuple


class RunTargets(NamedTuple):
    """One replay's medians, deg."""

    label: str
    spline_2m_deg: float
    dvl_2m_deg: float
    pilot_2m_deg: float
    bound_2m_deg: float
    spline_10m_deg: float
    pilot_10m_deg: float
    #: The DEM's own 10 m plane (NaN without a DEM).
    prior_10m_deg: float = float("nan")


def _median_or_nan(summary: dict[str, Any]) -> float:
    """A summary's median; NaN where it is missing or null (metrics.json writes NaN as null)."""
    v = summary.get("median")
    return float("nan") if v is None else float(v)


def read_targets(result: Path) -> RunTargets:
    """The medians of ``result/metrics.json`` (a replay of a simulated dive: it needs ``truth``)."""
    m: dict[str, Any] = json.loads((result / "metrics.json").read_text())
    if "truth" not in m:
        raise SystemExit(f"{result}: metrics.json has no truth (not a simulated dive)")
    p = m["truth"]["perpendicularity_deg"]
    return RunTargets(
        label=result.name,
        spline_2m_deg=p["within_2m"]["spline"]["median"],
        dvl_2m_deg=p["within_2m"]["dvl"]["median"],
        pilot_2m_deg=p["within_2m"]["pilot"]["median"],
        bound_2m_deg=m["truth"]["bounds_deg"]["at_survey_heading_2m"]["median"],
        spline_10m_deg=p["within_10m"]["spline"]["median"],
        pilot_10m_deg=p["within_10m"]["pilot"]["median"],
        prior_10m_deg=_median_or_nan(p["within_10m"].get("dem_plane_10m", {})),
    )


def misses_2m(r: RunTargets) -> bool:
    """The 2 m target missed: the spline above min(DVL-local, pilot)."""
    return r.spline_2m_deg > min(r.dvl_2m_deg, r.pilot_2m_deg)


def misses_10m(r: RunTargets) -> bool:
    """The 10 m target missed: the spline above the pilot, or above its own prior (the DEM's
    10 m plane, where there is one)."""
    return r.spline_10m_deg > r.pilot_10m_deg or r.spline_10m_deg > r.prior_10m_deg


def _spline_and_pilot(
    ax: Any,
    runs: list[RunTargets],
    spline: list[float],
    pilot: list[float],
    missed: list[bool],
    label: str,
    ylabel: str,
) -> None:
    """One panel's pilot and spline markers (red where ``missed``), log scale, legend."""
    x = list(range(len(runs)))
    ax.plot(x, pilot, "+", color="tab:green", ms=9, label="pilot")
    ax.scatter(x, spline, c=["tab:red" if m else "tab:blue" for m in missed], zorder=3)
    ax.plot([], [], "o", color="tab:blue", label=label)
    ax.set_ylabel(ylabel)
    ax.set_yscale("log")
    ax.legend(fontsize=7, loc="upper right")


def draw(runs: list[RunTargets], out: Path) -> None:
    """Write the two-panel figure to ``out`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = list(range(len(runs)))
    fig, (a2, a10) = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True)
    a2.bar(x, [r.bound_2m_deg for r in runs], color="0.85", label="bound at the survey heading")
    a2.plot(x, [r.dvl_2m_deg for r in runs], "x", color="0.3", label="DVL-local")
    _spline_and_pilot(
        a2,
        runs,
        [r.spline_2m_deg for r in runs],
        [r.pilot_2m_deg for r in runs],
        [misses_2m(r) for r in runs],
        "spline (red: above min(DVL-local, pilot))",
        "within 2 m, median (deg)",
    )
    a10.plot(
        x, [r.prior_10m_deg for r in runs], "s", mfc="none", color="tab:brown", label="DEM plane (prior)"
    )
    _spline_and_pilot(
        a10,
        runs,
        [r.spline_10m_deg for r in runs],
        [r.pilot_10m_deg for r in runs],
        [misses_10m(r) for r in runs],
        "spline (red: above the pilot or the prior)",
        "within 10 m, median (deg)",
    )
    a10.set_xticks(x, [r.label for r in runs], rotation=60, ha="right", fontsize=7)
    fig.suptitle("Perpendicularity targets per run (red: missed)")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main(argv: list[str]) -> None:
    parser = argparse.ArgumentParser(prog="python -m benches targets", description=__doc__)
    parser.add_argument("results", nargs="+", type=Path, help="replay result folders of simulated dives")
    parser.add_argument("--out", type=Path, required=True, help="PNG to write")
    args = parser.parse_args(argv)
    runs = [read_targets(r) for r in args.results]
    draw(runs, args.out)
    for r in runs:
        print(
            f"{r.label}: 2 m {r.spline_2m_deg:.2f} (DVL {r.dvl_2m_deg:.2f}, pilot {r.pilot_2m_deg:.2f}, "
            f"bound {r.bound_2m_deg:.2f}){' MISS' if misses_2m(r) else ''}; 10 m {r.spline_10m_deg:.2f} "
            f"(pilot {r.pilot_10m_deg:.2f}, prior {r.prior_10m_deg:.2f}){' MISS' if misses_10m(r) else ''}"
        )
    print(f"wrote {args.out}")
