"""``--cp-per-km auto``: the map's knot spacing, and with a DEM how far the map may depart
from it, chosen from the dive's own first minutes.

A bank of replays over the first ``window_s`` seconds tries every candidate knot density
and, with a DEM, every candidate DEM-prior height sigma (``sigma_z_m``). Each candidate is
scored by the median absolute error of its survey-scale range prediction: every ping's
ranges predicted by the map as it was ``RunConfig.survey_lag_m`` of track earlier
(:class:`~seaspline.replay.predictors.SurveyScalePredictor`), ground that map had not seen.
The one-ping-ahead prediction is not the score: successive footprints overlap, so it rewards
a map that bends to the rocks just measured, and that map's normal is the worst at the
survey scale the command needs (docs/decisions/13-survey-scale-choice.md). The choice is the
most parsimonious candidate whose error is within ``tolerance`` of the best or within half
the DVL's range sigma of it: the coarsest density, then the smallest sigma (a map must earn
its freedom by more than the sensor can resolve). The one-ping-ahead errors are kept as
evidence, with the candidate they would pick.
"""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple, Protocol

import numpy as np

from seaspline.errors import PipelineError
from seaspline.io.dive import Dive
from seaspline.replay.config import RunConfig
from seaspline.replay.metrics import prediction_errors
from seaspline.replay.screen import PingScreen, RecordingScreen, ReplayedScreen

if TYPE_CHECKING:
    from seaspline.replay.pipeline import RunResult

#: Candidate densities, control points per km (knot spacings 40 m down to 7.1 m).
CANDIDATES_CP_PER_KM: tuple[float, ...] = (25.0, 35.0, 50.0, 70.0, 100.0, 140.0)
#: Candidate DEM-prior height sigmas, m (with a DEM, unless ``--set sigma_z_m`` fixes it).
CANDIDATES_SIGMA_Z_M: tuple[float, ...] = (0.1, 0.3, 1.0, 3.0)
#: Seconds of the dive the bank replays.
WINDOW_S = 180.0
#: A more parsimonious candidate is kept while its median error is within this fraction of
#: the best,
TOLERANCE = 0.10
#: or within this many range sigmas (``range_sigma_m`` of the run's filter settings).
NOISE_FRACTION = 0.5
#: A ping with at least this many ranges has bottom lock: the bank's window starts at the first.
MIN_LOCK_BEAMS = 3
#: The window starts at the first lock followed, over ``window_s``, by at least this share of
#: pings with lock (a stray ping at the surface is not a start).
MIN_START_LOCK_SHARE = 0.1
#: The window grows past ``window_s`` (to at most this many times it) while fewer than half of
#: its pings have bottom lock.
MAX_WINDOW_FACTOR = 4


class SpacingChoice(NamedTuple):
    """The chosen candidate and its evidence (``metrics.json`` ``cp_per_km_auto``)."""

    cp_per_km: float
    #: The DEM-prior height sigma chosen, m (None: not chosen, online or set by the user).
    sigma_z_m: float | None
    window_s: float
    #: When the bank's window starts, s after the dive's first time: its first bottom lock.
    window_start_s: float
    #: How long the window is, s: ``window_s``, longer where the lock is scarce.
    window_length_s: float
    tolerance: float
    #: The absolute tolerance: NOISE_FRACTION range sigmas, m.
    noise_floor_m: float
    #: Track length of the survey-scale prediction, m.
    lag_m: float
    candidates_cp_per_km: tuple[float, ...]
    #: Each candidate's DEM-prior sigma, m (None where not varied).
    candidates_sigma_z_m: tuple[float | None, ...]
    #: Median absolute survey-scale range prediction error of each candidate, m (the score).
    median_abs_error_m: tuple[float, ...]
    #: Median absolute one-ping-ahead prediction error of each candidate, m (evidence).
    next_ping_median_abs_error_m: tuple[float, ...]
    #: The candidate (index) the same rule picks on the one-ping-ahead errors (-1: none
    #: predicted a beam one ping ahead).
    next_ping_pick: int
    #: Beams each candidate predicted at the survey scale.
    beams: tuple[int, ...]
    #: Why the choice fell back (no candidate predicted at the survey scale: it is then the
    #: one-ping-ahead pick, else the run's fixed density); None when it did not.
    fallback: str | None = None

    def as_json(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in self._asdict().items()}

    def applied_to(self, cfg: RunConfig) -> RunConfig:
        """``cfg`` at the chosen density and DEM sigma, with a prediction level where the
        one-ping-ahead pick is finer (and ``cfg.two_level``); no longer ``auto``."""
        overrides = dict(cfg.filter_overrides)
        if self.sigma_z_m is not None:
            overrides["sigma_z_m"] = self.sigma_z_m
        j = self.next_ping_pick
        two_level = cfg.two_level and j >= 0 and self.candidates_cp_per_km[j] > self.cp_per_km
        return dataclasses.replace(
            cfg,
            cp_per_km=self.cp_per_km,
            cp_per_km_auto=False,
            filter_overrides=overrides,
            fine_cp_per_km=self.candidates_cp_per_km[j] if two_level else None,
            fine_sigma_z_m=self.candidates_sigma_z_m[j] if two_level else None,
        )


def bottom_window(dive: Dive, window_s: float) -> tuple[Dive, float, float]:
    """The samples the bank replays, when they start (s after the dive's first time) and how
    long they last (s).

    They start at the first bottom lock (a ping with at least ``MIN_LOCK_BEAMS`` ranges, followed
    by ``MIN_START_LOCK_SHARE`` of lock over ``window_s``): a
    real log often begins at the surface or in the descent, minutes without a range (the
    Workhorse log of docs/results.md: 759 s), and a window of those scores nothing. They end
    ``window_s`` later, or later still (up to ``MAX_WINDOW_FACTOR`` x ``window_s``) until at
    least half of the window's pings have bottom lock. Without any lock, the first
    ``window_s`` from the first finite time (the bank then falls back and says so).
    """
    s = dive.samples
    t = np.asarray(s.t_s, dtype=float)
    finite = np.isfinite(t)
    if not finite.any():
        raise PipelineError(f"{dive.path}: no finite sample time to choose a knot spacing from")
    # Times may go backwards (the input screen drops those pings): cut on the running maximum.
    running = np.maximum.accumulate(np.where(finite, t, -np.inf))
    ranges = np.asarray(s.ranges_m, dtype=float)
    lock = finite & ((np.isfinite(ranges) & (ranges > 0)).sum(axis=1) >= MIN_LOCK_BEAMS)
    i0 = int(np.argmax(finite))
    locked = np.flatnonzero(lock)
    if locked.size:
        # The first lock that is not a stray ping: a tenth of the next window_s has lock.
        cum = np.concatenate([[0], np.cumsum(lock)])
        ends = np.searchsorted(running, running[locked] + window_s, "right")
        share = (cum[ends] - cum[locked]) / np.maximum(ends - locked, 1)
        held = locked[share >= MIN_START_LOCK_SHARE]
        i0 = int(held[0]) if held.size else int(locked[0])
    t0 = float(running[i0])
    end_s, limit_s = t0 + window_s, t0 + MAX_WINDOW_FACTOR * window_s
    while True:
        n = int(np.searchsorted(running, end_s, "right"))
        if not locked.size or lock[i0:n].mean() >= 0.5 or end_s >= limit_s:
            break
        end_s += 0.5 * window_s  # half-window steps while the lock is scarce
    head = dive.rows(slice(i0, n))
    head_t = np.asarray(head.samples.t_s, dtype=float)
    length_s = float(np.nanmax(head_t) - np.nanmin(head_t)) if np.isfinite(head_t).any() else 0.0
    return head, t0 - float(t[finite][0]), length_s


class ReplayFn(Protocol):
    """What the bank replays each candidate with (:func:`seaspline.replay.pipeline.run_dive`;
    passed in, so the bank does not import the pipeline that calls it)."""

    def __call__(
        self, dive: Dive, cfg: RunConfig, *, dem_path: Path | None, screen: PingScreen, score_only: bool
    ) -> RunResult: ...


def parsimonious_pick(
    errors: list[float], order: list[tuple[float, float]], tolerance: float, floor_m: float
) -> int | None:
    """The index of the first candidate in ``order`` (sort keys, most parsimonious first)
    whose error is within max(``tolerance`` x best, ``floor_m``) of the best; None if no
    error is finite."""
    err = np.array(errors, dtype=float)
    if not np.isfinite(err).any():
        return None
    best = float(np.nanmin(err))
    limit = best + max(tolerance * best, floor_m)
    ok = [i for i, e in enumerate(errors) if np.isfinite(e) and e <= limit]
    return min(ok, key=lambda i: order[i])


def choose_spacing(
    dive: Dive,
    cfg: RunConfig,
    replay: ReplayFn,
    dem_path: Path | None = None,
    window_s: float = WINDOW_S,
    candidates_cp_per_km: tuple[float, ...] = CANDIDATES_CP_PER_KM,
    candidates_sigma_z_m: tuple[float, ...] = CANDIDATES_SIGMA_Z_M,
    tolerance: float = TOLERANCE,
    noise_fraction: float = NOISE_FRACTION,
) -> SpacingChoice:
    """Replay (``replay``) the first ``window_s`` s of ``dive`` for each candidate (``cfg`` otherwise) and
    return the coarsest density, then the smallest DEM-prior sigma, whose median survey-scale
    prediction error exceeds the smallest by at most max(``tolerance`` x smallest,
    ``noise_fraction`` x range sigma); a candidate that predicts no beam 10 m ahead is not
    chosen on that score (with none, the one-ping-ahead pick is taken, else ``cfg``'s density,
    and ``fallback`` says why). The sigmas are tried only with DEM initialisation and when
    ``sigma_z_m`` is not set."""
    from seaspline.replay.config import resolve_filter_settings

    head, start_s, length_s = bottom_window(dive, window_s)
    vary_sigma = cfg.init == "dem" and "sigma_z_m" not in cfg.filter_overrides
    sigmas: tuple[float | None, ...] = candidates_sigma_z_m if vary_sigma else (None,)
    grid = list(itertools.product(candidates_cp_per_km, sigmas))
    survey: list[float] = []
    next_ping: list[float] = []
    beams: list[int] = []
    # The screen reads only the input: the first candidate records it, the others replay it.
    recorded = RecordingScreen(cfg.screen)
    for cp, sigma_z in grid:
        overrides = dict(cfg.filter_overrides)
        if sigma_z is not None:
            overrides["sigma_z_m"] = sigma_z
        trial = dataclasses.replace(
            cfg,
            cp_per_km=cp,
            cp_per_km_auto=False,
            filter_overrides=overrides,
            fine_cp_per_km=None,
            fine_sigma_z_m=None,
        )
        screen: PingScreen
        if len(recorded.tape) == len(head.samples):
            screen = ReplayedScreen(recorded)
        else:
            # The first candidate, or one after a candidate that stopped before the end.
            recorded = screen = RecordingScreen(cfg.screen)
        try:
            res = replay(head, trial, dem_path=dem_path, screen=screen, score_only=True)
        except PipelineError:
            # No map in the window (e.g. the online initialisation did not complete).
            survey.append(float("nan"))
            next_ping.append(float("nan"))
            beams.append(0)
            continue
        e = prediction_errors(head.samples.ranges_m, np.array(res.records.survey_predicted_range_m))
        survey.append(float(e["median_abs_m"]))
        beams.append(int(e["n"]))
        one = prediction_errors(head.samples.ranges_m, np.array(res.records.predicted_range_m))
        next_ping.append(float(one["median_abs_m"]))
    floor_m = noise_fraction * resolve_filter_settings(cfg, dive).range_sigma_m
    order = [(cp, sz if sz is not None else 0.0) for cp, sz in grid]
    pick = parsimonious_pick(survey, order, tolerance, floor_m)
    one_pick = parsimonious_pick(next_ping, order, tolerance, floor_m)
    fallback = None
    if pick is None:
        fallback = (
            f"no candidate predicted a beam {cfg.survey_lag_m:g} m of track ahead in the "
            f"{length_s:.0f} s from {start_s:.0f} s (no bottom lock, or the vehicle hardly moved)"
        )
        pick = one_pick
    cp_per_km, sigma_z_m = grid[pick] if pick is not None else (cfg.cp_per_km, None)
    if pick is None:
        fallback = f"{fallback}, nor one ping ahead: the run's {cfg.cp_per_km:g} cp/km"
    return SpacingChoice(
        cp_per_km,
        sigma_z_m,
        window_s,
        start_s,
        length_s,
        tolerance,
        floor_m,
        cfg.survey_lag_m,
        tuple(cp for cp, _ in grid),
        tuple(sz for _, sz in grid),
        tuple(survey),
        tuple(next_ping),
        one_pick if one_pick is not None else -1,
        tuple(beams),
        fallback,
    )
