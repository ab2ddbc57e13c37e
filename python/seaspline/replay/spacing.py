"""``--cp-per-km auto``: the knot spacing chosen from the dive's own first minutes.

A bank of replays at candidate densities over the first ``window_s`` seconds scores each by
the median absolute error of its causal range prediction (each ping's ranges predicted from
the map before the ping is used: beams the map has not seen). Finer knots predict at least
as well on every dive measured, so the choice is the coarsest density whose error is within
``tolerance`` of the best one or within half the DVL's range sigma of it (the parsimony rule
of model selection: a finer map must earn its extra freedom by more than the sensor can
resolve). Evidence and reasons: docs/decisions.md "Knot spacing from the data".
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from seaspline.errors import PipelineError
from seaspline.io.dive import Dive
from seaspline.replay.config import RunConfig
from seaspline.replay.metrics import prediction_errors

#: Candidate densities, control points per km (knot spacings 40 m down to 7.1 m).
CANDIDATES_CP_PER_KM: tuple[float, ...] = (25.0, 35.0, 50.0, 70.0, 100.0, 140.0)
#: Seconds of the dive the bank replays.
WINDOW_S = 180.0
#: A coarser density is kept while its median error is within this fraction of the best,
TOLERANCE = 0.10
#: or within this many range sigmas (``range_sigma_m`` of the run's filter settings).
NOISE_FRACTION = 0.5


class SpacingChoice(NamedTuple):
    """The chosen density and its evidence (``metrics.json`` ``cp_per_km_auto``)."""

    cp_per_km: float
    window_s: float
    tolerance: float
    #: The absolute tolerance: NOISE_FRACTION range sigmas, m.
    noise_floor_m: float
    candidates_cp_per_km: tuple[float, ...]
    #: Median absolute range prediction error of each candidate over the window, m.
    median_abs_error_m: tuple[float, ...]
    #: Beams each candidate predicted.
    beams: tuple[int, ...]

    def as_json(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in self._asdict().items()}


def first_seconds(dive: Dive, window_s: float) -> Dive:
    """The dive's samples up to ``window_s`` after its first finite time."""
    s = dive.samples
    t = np.asarray(s.t_s, dtype=float)
    finite = t[np.isfinite(t)]
    if finite.size == 0:
        raise PipelineError(f"{dive.path}: no finite sample time to choose a knot spacing from")
    # Times may go backwards (the input screen drops those pings): cut on the running maximum.
    running = np.maximum.accumulate(np.where(np.isfinite(t), t, -np.inf))
    n = int(np.searchsorted(running, finite[0] + window_s, "right"))
    return dive.rows(slice(0, n))


def choose_spacing(
    dive: Dive,
    cfg: RunConfig,
    dem_path: Path | None = None,
    window_s: float = WINDOW_S,
    candidates_cp_per_km: tuple[float, ...] = CANDIDATES_CP_PER_KM,
    tolerance: float = TOLERANCE,
    noise_fraction: float = NOISE_FRACTION,
) -> SpacingChoice:
    """Replay the first ``window_s`` s of ``dive`` at each candidate density (``cfg``
    otherwise) and return the coarsest whose median range prediction error exceeds the
    smallest by at most max(``tolerance`` x smallest, ``noise_fraction`` x range sigma); a
    candidate that predicts no beam is never chosen."""
    from seaspline.replay.config import resolve_filter_settings
    from seaspline.replay.pipeline import run_dive

    head = first_seconds(dive, window_s)
    errors: list[float] = []
    beams: list[int] = []
    for cp in candidates_cp_per_km:
        res = run_dive(head, dataclasses.replace(cfg, cp_per_km=cp, cp_per_km_auto=False), dem_path=dem_path)
        e = prediction_errors(head.samples.ranges_m, np.array(res.records.predicted_range_m))
        errors.append(float(e["median_abs_m"]))
        beams.append(int(e["n"]))
    err = np.array(errors)
    if not np.isfinite(err).any():
        raise PipelineError(
            f"{dive.path}: --cp-per-km auto: no candidate predicted a beam in the first {window_s:g} s "
            "(no bottom lock?); give --cp-per-km a number"
        )
    best = float(np.nanmin(err))
    floor_m = noise_fraction * resolve_filter_settings(cfg, dive).range_sigma_m
    limit = best + max(tolerance * best, floor_m)
    ok = [i for i, e in enumerate(errors) if np.isfinite(e) and e <= limit]
    pick = min(ok, key=lambda i: candidates_cp_per_km[i])
    return SpacingChoice(
        candidates_cp_per_km[pick],
        window_s,
        tolerance,
        floor_m,
        tuple(candidates_cp_per_km),
        tuple(errors),
        tuple(beams),
    )
