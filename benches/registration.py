"""DEM registration accuracy: the registration alone (no spline map), fed each simulated
dive's navigated beam hits ping by ping, against B's truth (the navigation error minus the
DEM's misregistration) and against the held B of the default (B = 0, so its error is the
truth itself). Prints B's horizontal error per dive, m, and the ratio of the medians.

``python -m benches registration DIVE [DIVE ...] [--walk W] [--memory-s S]``: each DIVE a
simulated dive folder with ``truth/`` (``seaspline simulate``).
docs/decisions/10-dem-registration.md quotes its output.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from seaspline.frames import world_hits_m
from seaspline.io.dem import read_dem
from seaspline.io.dive import read_dive
from seaspline.replay.metrics import dem_bias_truth_m, read_truth_samples
from seaspline.replay.registration import DemRegistration, RegistrationSettings

F64 = NDArray[np.float64]


def registration_errors(dive_dir: Path, settings: RegistrationSettings) -> tuple[F64, F64, F64]:
    """Per ping: time (n,), s; the registration's horizontal error (n,), m; held B's (n,), m."""
    dive = read_dive(dive_dir)
    s = dive.samples
    _, dvl_pos, dirs = dive.beam_geometry()
    truth = read_truth_samples(dive_dir / "truth")
    nav_error = np.column_stack([s.east_m - truth["east_m"], s.north_m - truth["north_m"]])
    target = dem_bias_truth_m(nav_error, dive_dir / "truth")
    dem_path = dive.dem_path
    if dem_path is None:
        raise SystemExit(f"{dive_dir}: no DEM")
    reg = DemRegistration(read_dem(dem_path), settings)
    err = np.full(len(s.t_s), np.nan)
    for i in range(len(s.t_s)):
        if i > 0:
            reg.predict(float(s.t_s[i] - s.t_s[i - 1]))
        reg.update(world_hits_m(dvl_pos[i], s.ranges_m[i], dirs[i]), s.position_m[i][:2])
        err[i] = float(np.linalg.norm(reg.estimate().bias_m[:2] - target[i]))
    return s.t_s, err, np.linalg.norm(target, axis=1)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m benches registration", description=__doc__)
    parser.add_argument("dives", nargs="+", type=Path, help="simulated dive folders")
    parser.add_argument(
        "--walk", type=float, default=0.002, help="random walk, m/sqrt(s) (the replay's: 0.002)"
    )
    parser.add_argument(
        "--memory-s", type=float, default=RegistrationSettings.memory_s, help="fading memory, s"
    )
    args = parser.parse_args(argv)
    settings = RegistrationSettings(walk_m_per_sqrt_s=args.walk, memory_s=args.memory_s)
    print(f"registration alone, walk {args.walk} m/sqrt(s), memory {args.memory_s} s; B horizontal error, m")
    print("dive | median | p95 | max after 2 min | held B median | median ratio")
    for d in args.dives:
        t, err, held = registration_errors(d, settings)
        late = (t >= t[0] + 120.0) & np.isfinite(err)
        med, held_med = float(np.nanmedian(err)), float(np.median(held))
        late_max = f"{err[late].max():.2f}" if late.any() else "-"
        ratio = f"{med / held_med:.2f}" if held_med > 0 else "-"
        print(
            f"{d.name} | {med:.2f} | {np.nanpercentile(err, 95):.2f} | {late_max} | {held_med:.2f} | {ratio}",
            flush=True,
        )
