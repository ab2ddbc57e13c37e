"""Faults injected into a dive folder, and the command measured against the clean run.

:func:`inject` writes a copy of a dive folder with one or more faults in its ``samples.csv``
(and, for a simulated dive, its ``truth/truth_samples.csv`` kept row for row).
:func:`compare` replays the clean dive and each faulted copy and measures the spline command
against the clean one: perpendicularity (simulated dives: against the truth within 2 m) or
the angle between the faulted and the clean command normals (real logs, no truth), and the
largest heading change in 5 s. The faults and their times are fractions of the dive so they
fall after the map has started whatever the dive's length.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from seaspline.errors import SettingsError
from seaspline.io.dive import Samples, read_columns, read_dive, write_columns, write_dive
from seaspline.io.truth import truth_problem
from seaspline.replay.metrics import angle_deg, read_truth_samples

F64 = NDArray[np.float64]
Rows = NDArray[np.bool_]

#: Every single fault (issue text: docs/reliability.md "Faults in the data").
SINGLE_FAULTS: tuple[str, ...] = (
    "dropouts_30pct",
    "outliers_1pct",
    "outliers_5pct",
    "stuck_beam_60s",
    "nav_jump_20m",
    "nav_drift_5m",
    "heading_offset_10deg_60s",
    "time_backwards",
    "duplicate_ping",
    "gap_30s",
    "attitude_nan",
)
#: All single faults at once.
ALL_FAULTS = "all"


def _fault_time(s: Samples, fraction: float) -> int:
    """The sample nearest ``fraction`` of the dive's duration."""
    t = s.t_s
    return int(np.searchsorted(t, t[0] + fraction * (t[-1] - t[0])))


def _window(s: Samples, fraction: float, duration_s: float) -> NDArray[np.bool_]:
    i = _fault_time(s, fraction)
    t0 = float(s.t_s[i])
    return (s.t_s >= t0) & (s.t_s < t0 + duration_s)


def _outliers(s: Samples, prob: float, rng: np.random.Generator) -> Samples:
    """Fish and multipath: a fraction ``prob`` of the ranges cut to 20-70 % of their value."""
    r = s.ranges_m.copy()
    hit = (rng.random(r.shape) < prob) & np.isfinite(r)
    r[hit] *= rng.uniform(0.2, 0.7, int(hit.sum()))
    return replace(s, ranges_m=r)


def _apply(kind: str, s: Samples, rng: np.random.Generator) -> tuple[Samples, Rows]:
    """One fault on ``s``; returns the faulted samples and which of the input rows they keep."""
    keep = np.ones(len(s), dtype=bool)
    if kind == "dropouts_30pct":
        r = s.ranges_m.copy()
        r[rng.random(r.shape) < 0.3] = np.nan
        return replace(s, ranges_m=r), keep
    if kind == "outliers_1pct":
        return _outliers(s, 0.01, rng), keep
    if kind == "outliers_5pct":
        return _outliers(s, 0.05, rng), keep
    if kind == "stuck_beam_60s":
        w = _window(s, 0.35, 60.0)
        r = s.ranges_m.copy()
        first = int(np.flatnonzero(w)[0])
        b = int(rng.integers(r.shape[1]))
        value = r[first, b] if np.isfinite(r[first, b]) else float(np.nanmedian(r[:, b]))
        r[w, b] = value
        return replace(s, ranges_m=r), keep
    if kind == "nav_jump_20m":
        # A USBL outlier taken in by the navigation: 20 m off for 30 s, then back.
        w = _window(s, 0.4, 30.0)
        angle = rng.uniform(0.0, 2.0 * np.pi)
        return replace(
            s,
            east_m=s.east_m + w * 20.0 * np.sin(angle),
            north_m=s.north_m + w * 20.0 * np.cos(angle),
        ), keep
    if kind == "nav_drift_5m":
        t = s.t_s
        t0, t1 = t[0] + 0.2 * (t[-1] - t[0]), t[0] + 0.8 * (t[-1] - t[0])
        ramp = 5.0 * np.clip((t - t0) / (t1 - t0), 0.0, 1.0)
        angle = rng.uniform(0.0, 2.0 * np.pi)
        return replace(
            s, east_m=s.east_m + ramp * np.sin(angle), north_m=s.north_m + ramp * np.cos(angle)
        ), keep
    if kind == "heading_offset_10deg_60s":
        w = _window(s, 0.5, 60.0)
        return replace(s, heading_deg=np.mod(s.heading_deg + 10.0 * w, 360.0)), keep
    if kind == "time_backwards":
        # One time stamp 1 s back (a glitch), and the clock stepped 60 s back at 70 % (a reset).
        t = s.t_s.copy()
        i = _fault_time(s, 0.6)
        t[i] = t[i - 1] - 1.0  # backwards whatever the ping interval
        t[_fault_time(s, 0.7) :] -= 60.0
        return replace(s, t_s=t), keep
    if kind == "duplicate_ping":
        # Ten pings each sent twice (the copy takes the next ping's row).
        cols = _columns(s)
        for i in np.linspace(0.1, 0.9, 10):
            j = _fault_time(s, float(i))
            if 0 < j < len(s):
                for col in cols.values():
                    col[j] = col[j - 1]
        return _samples(s, cols), keep
    if kind == "gap_30s":
        keep = ~_window(s, 0.45, 30.0)
        return _select(s, keep), keep
    if kind == "attitude_nan":
        # 2 % of the samples lose one attitude angle, and all three are lost for 2 s.
        head, pitch, roll = s.heading_deg.copy(), s.pitch_deg.copy(), s.roll_deg.copy()
        lost = rng.random(len(s)) < 0.02
        which = rng.integers(3, size=len(s))
        for k, arr in enumerate((head, pitch, roll)):
            arr[lost & (which == k)] = np.nan
            arr[_window(s, 0.55, 2.0)] = np.nan
        return replace(s, heading_deg=head, pitch_deg=pitch, roll_deg=roll), keep
    raise SettingsError(f"unknown fault {kind!r}; one of {', '.join(SINGLE_FAULTS)} or {ALL_FAULTS!r}")


def _columns(s: Samples) -> dict[str, F64]:
    cols = {
        name: getattr(s, name).copy()
        for name in ("t_s", "east_m", "north_m", "up_m", "heading_deg", "pitch_deg", "roll_deg", "ranges_m")
    }
    for name in ("altitude_m", "pilot_heading_deg", "pilot_tilt_deg", "segment"):
        if getattr(s, name) is not None:
            cols[name] = getattr(s, name).copy()
    return cols


def _samples(s: Samples, cols: dict[str, Any]) -> Samples:
    return replace(s, **cols)


def _select(s: Samples, keep: Rows) -> Samples:
    return _samples(s, {name: col[keep] for name, col in _columns(s).items()})


def inject(dive_dir: Path, out: Path, faults: Sequence[str], seed: int = 0) -> Path:
    """Write ``out``: the dive folder ``dive_dir`` with ``faults`` (names from
    :data:`SINGLE_FAULTS`, or :data:`ALL_FAULTS`) applied in order; ``truth/`` is copied with
    its per-sample rows kept in step (not copied when it is not a usable truth,
    :func:`~seaspline.io.truth.truth_problem`). Returns ``out``."""
    dive = read_dive(dive_dir)
    names = list(SINGLE_FAULTS) if list(faults) == [ALL_FAULTS] else list(faults)
    if "time_backwards" in names:
        # Last: the others place their windows by time, which must still increase.
        names = [n for n in names if n != "time_backwards"] + ["time_backwards"]
    rng = np.random.default_rng(seed)
    s = dive.samples
    keep = np.ones(len(s), dtype=bool)
    for name in names:
        s, kept = _apply(name, s, rng)
        keep[np.flatnonzero(keep)[~kept]] = False
    if out.exists():
        shutil.rmtree(out)
    write_dive(out, dive.meta, s)
    for extra in dive_dir.iterdir():
        if extra.name.startswith("dem.") or extra.name == "README.md":
            shutil.copy2(extra, out / extra.name)
    truth = dive_dir / "truth"
    # A truth/ that is not seaspline's is left behind (the clean replay warns of it).
    if truth.is_dir() and truth_problem(truth, len(dive.samples)) is None:
        shutil.copytree(truth, out / "truth")
        rows = read_truth_samples(truth)
        write_columns(out / "truth" / "truth_samples.csv", {k: v[keep] for k, v in rows.items()})
    (out / "faults.json").write_text(
        json.dumps({"faults": names, "seed": seed, "kept_rows": int(keep.sum())})
    )
    np.save(out / "faults_kept_rows.npy", keep)
    return out


@dataclass(frozen=True)
class FaultScore:
    """One replay against the clean one."""

    fault: str
    #: Perpendicularity of the spline command within 2 m, median, deg (NaN without truth).
    perpendicularity_deg: float
    #: Median angle between this run's command normal and the clean run's, deg.
    deviation_from_clean_deg: float
    #: Largest heading change of the spline command in any 5 s, deg.
    max_heading_change_5s_deg: float
    valid_fraction: float
    #: ``metrics.json`` ``faults.detected``: count per kind.
    detected: dict[str, int]
    beams_rejected: int


def _normals(result_dir: Path) -> F64:
    """The spline command normals (n, 3) of ``commands.csv`` (NaN where there is none)."""
    c = read_columns(result_dir / "commands.csv")
    return np.column_stack([c["normal_east"], c["normal_north"], c["normal_up"]])


def score(
    fault: str, result_dir: Path, metrics: dict[str, Any], clean_normals: F64 | None, kept: Rows | None
) -> FaultScore:
    """The :class:`FaultScore` of a replay written to ``result_dir`` with ``metrics``."""
    truth = metrics.get("truth", {})
    perp = truth.get("perpendicularity_deg", {}).get("within_2m", {}).get("spline", {}).get("median", np.nan)
    normals = _normals(result_dir)
    deviation = 0.0
    if clean_normals is not None:
        ref = clean_normals[kept] if kept is not None else clean_normals
        d = angle_deg(normals, ref)
        deviation = float(np.nanmedian(d)) if np.isfinite(d).any() else float("nan")
    valid = float(metrics["filter"]["commands_valid"]) / max(int(metrics["samples"]), 1)
    detected = {k: int(v["count"]) for k, v in metrics["faults"]["detected"].items()}
    return FaultScore(
        fault,
        float(perp),
        deviation,
        float(metrics["smoothness"]["spline"]["max_change_5s_deg"]),
        valid,
        detected,
        int(metrics["faults"]["beams"]["rejected_by_gate"]["count"]),
    )


def compare(
    dive_dir: Path,
    work: Path,
    faults: Sequence[str],
    replay: Callable[[Path, Path], dict[str, Any]],
    seed: int = 0,
    progress: Callable[[str], None] | None = None,
) -> list[FaultScore]:
    """Replay ``dive_dir`` clean and with each of ``faults`` (each name one run, ``all`` every
    single fault at once) under ``work``; ``replay(dive, out)`` writes a result folder and
    returns its metrics. The first score is the clean run's."""
    say = progress or (lambda msg: None)
    say("clean")
    clean_dir = work / "clean"
    clean_metrics = replay(dive_dir, clean_dir)
    clean_normals = _normals(clean_dir)
    scores = [score("clean", clean_dir, clean_metrics, clean_normals, None)]
    for fault in faults:
        say(fault)
        faulted = inject(dive_dir, work / f"dive-{fault}", [fault], seed)
        kept = np.load(faulted / "faults_kept_rows.npy")
        out = work / f"result-{fault}"
        scores.append(score(fault, out, replay(faulted, out), clean_normals, kept))
    return scores


def table(scores: Sequence[FaultScore]) -> str:
    """A markdown table of ``scores`` (the first is the clean run), with the ratios the goal
    is stated in: perpendicularity / clean < 1.5 and max heading change <= the clean max."""
    clean = scores[0]
    lines = [
        "| fault | perp. 2 m median (deg) | x clean | deviation from clean (deg) | max heading "
        "change 5 s (deg) | <= clean max | valid | detected |",
        "|---|---:|---:|---:|---:|---|---:|---|",
    ]
    for s in scores:
        ratio = s.perpendicularity_deg / clean.perpendicularity_deg
        ok = s.max_heading_change_5s_deg <= clean.max_heading_change_5s_deg + 1e-9
        detected = ", ".join(f"{k} {v}" for k, v in s.detected.items()) or "-"
        if s.beams_rejected:
            detected += f"; gate {s.beams_rejected} beams"
        lines.append(
            f"| {s.fault} | {s.perpendicularity_deg:.3f} | {ratio:.2f} | {s.deviation_from_clean_deg:.2f} | "
            f"{s.max_heading_change_5s_deg:.1f} | {'yes' if ok else 'no'} | {s.valid_fraction:.3f} | "
            f"{detected} |"
        )
    return "\n".join(lines)
