"""DEM registration accuracy: the registration alone (no spline map), fed each simulated
dive's navigated beam hits ping by ping, against B's truth (the navigation error minus the
DEM's misregistration) and against the held B of the default (B = 0, so its error is the
truth itself). Prints B's horizontal error per dive, m, and the ratio of the medians.

Also B's NEES against the truth per degree of freedom (horizontal, 2 dof; 1 is consistent) and the crossing
disagreement (:mod:`seaspline.replay.crossings`) with the hits moved by the estimate and as
navigated (B held).

``python -m benches registration DIVE [DIVE ...] [--walk W] [--memory-s S] [--drift PCT]``:
each DIVE a simulated dive folder with ``truth/`` (``seaspline simulate``); the drift
defaults to the dive's ``navigation_drift_percent`` (0 when absent).
docs/decisions/10-dem-registration.md quotes its output.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from seaspline.io.dem import read_dem
from seaspline.io.dive import read_dive
from seaspline.replay.crossings import CrossingDisagreement, crossing_disagreement
from seaspline.replay.metrics import bias_nees, dem_bias_truth_m, read_truth_samples
from seaspline.replay.registration import DemRegistration, RegistrationSettings, register_pings

F64 = NDArray[np.float64]


class RegistrationRun(NamedTuple):
    """Per ping: time (n,), s; the registration's horizontal error (n,), m; held B's (n,), m;
    NEES (n,); and the crossing disagreement with the estimate and held."""

    t_s: F64
    error_m: F64
    held_m: F64
    nees: F64
    crossings: CrossingDisagreement
    crossings_held: CrossingDisagreement


def registration_errors(
    dive_dir: Path, settings: RegistrationSettings, drift_percent: float | None = None
) -> RegistrationRun:
    """The registration fed ``dive_dir``'s pings; ``drift_percent`` None: the dive's own."""
    dive = read_dive(dive_dir)
    s = dive.samples
    truth = read_truth_samples(dive_dir / "truth")
    nav_error = np.column_stack([s.east_m - truth["east_m"], s.north_m - truth["north_m"]])
    target = dem_bias_truth_m(nav_error, dive_dir / "truth")
    dem_path = dive.dem_path
    if dem_path is None:
        raise SystemExit(f"{dive_dir}: no DEM")
    if drift_percent is None:
        drift_percent = dive.meta.navigation_drift_percent or 0.0
    reg = DemRegistration(read_dem(dem_path), dataclasses.replace(settings, drift_percent=drift_percent))
    hits = dive.beam_hits_m()
    track = register_pings(reg, s.t_s, hits, s.position_m[:, :2])
    err = np.linalg.norm(track.bias_m[:, :2] - target, axis=1)
    nees = bias_nees(track.bias_m[:, :2] - target, track.cov_en_m2) / 2.0
    bias = track.bias_m
    return RegistrationRun(
        s.t_s,
        err,
        np.linalg.norm(target, axis=1),
        nees,
        crossing_disagreement(s.t_s, hits, bias),
        crossing_disagreement(s.t_s, hits, None),
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m benches registration", description=__doc__)
    parser.add_argument("dives", nargs="+", type=Path, help="simulated dive folders")
    parser.add_argument(
        "--walk", type=float, default=0.002, help="random walk, m/sqrt(s) (the replay's: 0.002)"
    )
    parser.add_argument(
        "--memory-s", type=float, default=RegistrationSettings.memory_s, help="fading memory, s"
    )
    parser.add_argument(
        "--drift", type=float, default=None, help="navigation drift, %% of distance (default: the dive's)"
    )
    args = parser.parse_args(argv)
    settings = RegistrationSettings(walk_m_per_sqrt_s=args.walk, memory_s=args.memory_s)
    print(f"registration alone, walk {args.walk} m/sqrt(s), memory {args.memory_s} s; B horizontal error, m")
    print(
        "dive | median | p95 | max after 2 min | held B median | median ratio | NEES/dof mean / median"
        " | crossing dz median, p95 (held), m"
    )
    for d in args.dives:
        r = registration_errors(d, settings, args.drift)
        t, err = r.t_s, r.error_m
        late = (t >= t[0] + 120.0) & np.isfinite(err)
        med, held_med = float(np.nanmedian(err)), float(np.median(r.held_m))
        late_max = f"{err[late].max():.2f}" if late.any() else "-"
        ratio = f"{med / held_med:.2f}" if held_med > 0 else "-"
        c, ch = r.crossings, r.crossings_held
        print(
            f"{d.name} | {med:.2f} | {np.nanpercentile(err, 95):.2f} | {late_max} | {held_med:.2f} | {ratio}"
            f" | {np.nanmean(r.nees):.2f} / {np.nanmedian(r.nees):.2f}"
            f" | {c.median_m:.3f}, {c.p95_m:.3f} ({ch.median_m:.3f}, {ch.p95_m:.3f}) n={c.pairs}",
            flush=True,
        )
