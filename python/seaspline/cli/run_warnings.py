"""What ``seaspline run`` warns about after its summary line: a run that finished but whose
commands should not be trusted as they stand (docs/decisions/38-degraded-run-warnings.md).

Each check reads the result folder the run wrote (``metrics.json``'s numbers as returned by the
run, ``commands.csv``, ``ranges.npz``) and the dive's ``dive.json``, and gives one line:

- few valid commands: under :data:`MIN_VALID_SHARE` of the samples;
- ``--cp-per-km auto`` fell back (``metrics.json`` ``cp_per_km_auto.fallback``);
- the map predicts the ranges worse than the previous ping's DVL plane or a flat floor at the
  previous altitude, by the median absolute error over the same beams;
- most commands tilted past the vertical (more than :data:`MAX_SHARE_PAST_VERTICAL` of them
  beyond :data:`TILT_BOUND_DEG` by over :data:`TILT_TOLERANCE_DEG`): the camera would look
  back, which a mount that points at most straight down cannot do, and most of a dive facing
  downhill says the heading reference is wrong;
- headings relative to an assumed heading (a bag imported with ``--assume-heading-deg``);
- a navigation that jumped beyond ``screen.nav_reset_m`` (the map restarted) or began off the DEM.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from seaspline.io.dive import DiveMeta, read_columns

F64 = NDArray[np.float64]

#: Below this share of samples with a valid command, the run says so. The real logs give 0.93
#: (river, 774/831) and 0.69 (Workhorse, 1195/1721); the A50 bag without position 0.24.
MIN_VALID_SHARE = 0.5

#: Camera depression below horizontal, deg, past which a command looks back beyond straight
#: down (docs/formats.md "Commands"); live's default mount (pitch -90..30 deg) stops at 90.
TILT_BOUND_DEG = 90.0

#: Beyond the bound by less than this, deg, is near-flat ground under a held or lagging heading,
#: not a look back.
TILT_TOLERANCE_DEG = 5.0

#: The share of valid commands past the vertical above which the run says so. Measured
#: 2026-12-24 (beyond 95 deg): the A50 bag on an assumed heading 0.77, the river log 0.21, a
#: 600 s rocky-reef dive 0.095 (its heading lags the reef's turns), the Workhorse 0.
MAX_SHARE_PAST_VERTICAL = 0.5


class DegradedRunWarning(UserWarning):
    """A run that finished but is degraded (one line each on the command line)."""


def few_valid(metrics: dict[str, Any]) -> str | None:
    """The line for a run with few valid commands, naming when the map started."""
    valid, n = int(metrics["filter"]["commands_valid"]), int(metrics["samples"])
    if n == 0 or valid >= MIN_VALID_SHARE * n:
        return None
    started = metrics.get("init_time_s")
    when = f"; the map started {started:.1f} s into the dive" if isinstance(started, float) else ""
    return f"only {valid} of {n} samples ({valid / n:.0%}) have a valid command{when}"


def auto_fell_back(metrics: dict[str, Any]) -> str | None:
    """The line for a ``--cp-per-km auto`` that fell back, with the bank's reason."""
    auto = metrics.get("cp_per_km_auto")
    if not auto or not auto.get("fallback"):
        return None
    return f"--cp-per-km auto fell back to {metrics['cp_per_km']:g} cp/km: {auto['fallback']}"


def worse_prediction(ranges: dict[str, F64], relief_memory: bool = True) -> str | None:
    """The line for a map whose causal range prediction is worse than the DVL plane's or a
    flat floor's; ``ranges`` holds ``ranges.npz``'s (n, K) arrays ``measured_m``,
    ``spline_m``, ``dvl_local_m`` and ``flat_m``, m. All are compared on the beams every one
    of them predicted (the map starts later than the others). With the relief memory off (the
    live loop's setting, which ``--as-recorded`` replays) the line says that is the likely why."""
    measured = ranges["measured_m"]
    ok = np.isfinite(measured) & (measured > 0)
    for key in ("spline_m", "dvl_local_m", "flat_m"):
        ok &= np.isfinite(ranges[key])
    if not ok.any():
        return None

    def median_m(key: str) -> float:
        return float(np.median(np.abs(ranges[key][ok] - measured[ok])))

    spline = median_m("spline_m")
    worse = [
        f"{name} ({other:.3f} m)"
        for name, other in (("the DVL plane", median_m("dvl_local_m")), ("a flat floor", median_m("flat_m")))
        if spline > other
    ]
    if not worse:
        return None
    why = (
        ""
        if relief_memory
        else " (the relief memory is off, as live runs it: the map alone holds no relief finer than its "
        'knots, which the DVL plane sees; docs/decisions/13-survey-scale-choice.md "Relief memory")'
    )
    return (
        f"the map predicts the ranges worse than {' and '.join(worse)}: median error {spline:.3f} m "
        f"on the {int(ok.sum())} beams all predicted{why}"
    )


def tilt_past_vertical(commands: dict[str, F64]) -> str | None:
    """The line for commands whose tilt (``commands.csv`` ``tilt_deg``, deg) looks back past
    straight down, with how many were held headings."""
    valid = commands["valid"] == 1
    tilt = commands["tilt_deg"][valid]
    past = tilt > TILT_BOUND_DEG + TILT_TOLERANCE_DEG
    if past.sum() <= MAX_SHARE_PAST_VERTICAL * len(tilt):
        return None
    held = int((commands["heading_held"][valid][past] == 1).sum())
    return (
        f"{int(past.sum())} of {int(valid.sum())} valid commands tilt the camera more than "
        f"{TILT_TOLERANCE_DEG:g} deg past the vertical, "
        f"up to {float(tilt.max()):.1f} deg ({held} of them on a held heading, not facing uphill): a "
        f"mount that points at most straight down stops at {TILT_BOUND_DEG:g} deg"
    )


def assumed_heading(meta: DiveMeta) -> str | None:
    """The line for a dive whose heading was assumed at import (``dive.json``
    ``source.assumed_heading_deg``; older imports: ``source.attitude`` "assumed ...")."""
    source = meta.extra.get("source")
    if not isinstance(source, dict):
        return None
    heading = source.get("assumed_heading_deg")
    if heading is None and not str(source.get("attitude", "")).startswith("assumed"):
        return None
    deg = f"{heading:g} deg, " if isinstance(heading, int | float) else ""
    return (
        f"the dive's heading was assumed at import ({deg}pitch and roll 0): every heading and tilt "
        "here is relative to it, not a compass bearing"
    )


#: How the navigation-reset line names the rule.
NAV_RESET_WORDS = "what a navigation error can be (screen.nav_reset_m)"


def navigation_reset(metrics: dict[str, Any]) -> str | None:
    """The line for a navigation that jumped beyond ``screen.nav_reset_m`` (the map restarted)
    or began off the DEM (``metrics.json`` ``faults.detected``)."""
    detected = metrics.get("faults", {}).get("detected", {})
    parts = []
    if "nav_reset" in detected:
        d = detected["nav_reset"]
        parts.append(
            f"the navigation jumped beyond {NAV_RESET_WORDS} {d['count']} time(s) (first at "
            f"{d['first_t_s']:.1f} s) and the map restarted there"
        )
    if "nav_implausible" in detected:
        parts.append(f"{detected['nav_implausible']['count']} far pings were dropped")
    if "off_dem" in detected:
        parts.append(f"{detected['off_dem']['count']} pings off the DEM came before the map could start")
    if not parts:
        return None
    return "; ".join(parts) + " (metrics.json faults: check the navigation)"


def degraded_run_warnings(metrics: dict[str, Any], result_dir: Path, meta: DiveMeta) -> list[str]:
    """Every warning line for the run whose ``metrics`` (``metrics.json``) and result folder
    ``result_dir`` are given, of the dive with ``meta``; empty when none applies."""
    with np.load(result_dir / "ranges.npz") as npz:
        ranges = {k: np.asarray(npz[k], dtype=float) for k in npz.files}
    lines = [
        assumed_heading(meta),
        few_valid(metrics),
        auto_fell_back(metrics),
        worse_prediction(ranges, bool(metrics.get("relief_memory", {}).get("on", True))),
        tilt_past_vertical(read_columns(result_dir / "commands.csv")),
        navigation_reset(metrics),
    ]
    return [line for line in lines if line is not None]
