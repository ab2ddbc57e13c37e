"""The input screen: faults a ping can carry that the map must not read as terrain, caught
before the filter sees the ping, each one handled and logged (``metrics.json`` ``faults``).

Per ping, in this order (docs/reliability.md "Faults in the data" has the measured effect):

- **time**: a time that does not increase drops the ping (``duplicate_ping`` when it repeats
  the previous ping exactly, else ``time_backwards``); after :attr:`ScreenSettings.clock_reset_pings`
  such pings in a row the clock is taken to have been reset and is re-based onto the last good
  time (``clock_reset``); a jump forward beyond :attr:`ScreenSettings.clock_jump_s` is re-based
  the same way (``clock_jump``); a pause beyond :attr:`ScreenSettings.gap_s` is logged (``gap``)
  and the map's time update spans it;
- **pose**: a non-finite position, heading or attitude drops the ping (``pose_nan``);
- **navigation jumps**: a navigated position further than :attr:`ScreenSettings.nav_jump_m`
  (plus :attr:`ScreenSettings.nav_speed_m_s` per second) from where the recent velocity puts it
  is a jump (a USBL outlier taken in by the navigation, a reset): the position is held
  continuous by a correction that then decays with :attr:`ScreenSettings.nav_correction_tau_s`,
  so a jump that returns cancels and one that stays is handed to the bias slowly (``nav_jump``);
- **navigation resets**: a jump beyond :attr:`ScreenSettings.nav_reset_m` is no error a bias
  could absorb (a navigation reset, a teleport, a first fix far from the rest): the ping is
  dropped (``nav_implausible``) and, once :attr:`ScreenSettings.nav_reset_pings` pings in a row
  agree on the new place, the map restarts there as at a new navigation segment
  (``nav_reset``); a lone far ping (an outlier that returns) is dropped and forgotten;
- **heading jumps**: a heading further than :attr:`ScreenSettings.heading_jump_deg` from its
  recent rate's prediction is logged (``heading_jump``) but used as it is: without a gyro a
  compass step cannot be told from a fast turn (the real Workhorse log, pinging every 1.5 s,
  turns by up to 141 deg between pings), and a 10 deg offset held for 60 s moves the command
  by less than the clean run's own spread (docs/reliability.md "Faults in the data");
- **stuck beams**: a beam whose range has not changed for :attr:`ScreenSettings.stuck_s` while
  another beam's has is taken as frozen and not used until it changes (``stuck_beam``);
- **short-range spikes**: a range shorter than ``1 - spike_fraction`` of the median of the
  beam's last :attr:`ScreenSettings.spike_window` ranges is a fish or multipath return and is
  not used (``range_spike``). Only short ones: what sits in a beam returns early, while a
  range that grows suddenly is what a beam sees past an edge. The median includes the
  rejected ranges, so a real step in the terrain is taken once it fills more than half
  the window.

The screen is the same object in a replay and in the live loop (it lives in the pipeline
step), so a recording replays to the live commands.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from seaspline.frames import wrap_deg

F64 = NDArray[np.float64]

#: How many events of each kind are kept in full (every event is counted).
MAX_EVENTS_PER_KIND = 20


@dataclass(frozen=True)
class ScreenSettings:
    """Thresholds of :class:`PingScreen` (metres, seconds, degrees)."""

    #: A pause longer than this is logged as a gap, s.
    gap_s: float = 10.0
    #: A forward time jump longer than this is a clock jump and is re-based, s.
    clock_jump_s: float = 3600.0
    #: This many pings in a row whose time went backwards: the clock was reset.
    clock_reset_pings: int = 5
    #: A navigated position this far from its prediction (plus ``nav_speed_m_s`` per second
    #: since the last ping) is a navigation jump, m.
    nav_jump_m: float = 3.0
    nav_speed_m_s: float = 1.0
    #: The jump correction decays with this time constant, s.
    nav_correction_tau_s: float = 300.0
    #: A jump larger than this, m, is a navigation reset, not an error to hold continuous: the
    #: map's bias and window absorb metres, never hundreds of metres (the largest USBL outliers
    #: the simulator and the real logs hold are 25 m and 20 m).
    nav_reset_m: float = 100.0
    #: Pings in a row that must agree on the new place before the map restarts there.
    nav_reset_pings: int = 5
    #: The fastest a survey vehicle moves, m/s: ``nav_reset_m`` grows by this per second since the
    #: last ping (an AUV transits at 2-3 m/s).
    nav_reset_speed_m_s: float = 5.0
    #: A heading this far from its prediction (plus ``heading_rate_deg_s`` per second) is a
    #: heading jump, deg.
    heading_jump_deg: float = 5.0
    heading_rate_deg_s: float = 5.0
    #: A beam unchanged (to ``stuck_tolerance_m``) this long and for at least
    #: ``stuck_min_pings`` pings while another beam changed by more than
    #: ``stuck_other_change_m`` is stuck, s. (A DVL reporting to the centimetre over flat
    #: ground repeats a range for a few pings.)
    stuck_s: float = 5.0
    stuck_min_pings: int = 10
    stuck_tolerance_m: float = 1e-6
    stuck_other_change_m: float = 0.05
    #: A range below (1 - spike_fraction) x the median of the beam's last spike_window
    #: ranges is a spike.
    spike_fraction: float = 0.25
    spike_window: int = 5
    #: Time constant of the velocity and heading-rate estimates the jumps are judged by, s.
    rate_tau_s: float = 3.0


def validated(settings: ScreenSettings) -> ScreenSettings:
    """``settings`` if every threshold is usable, else :class:`SettingsError` naming it: the
    time constants and ``gap_s``/``clock_jump_s``/``stuck_s`` > 0, the counts >= 1, the rest
    >= 0 and finite."""
    from dataclasses import fields

    from seaspline.errors import SettingsError

    positive = {
        "gap_s",
        "clock_jump_s",
        "stuck_s",
        "rate_tau_s",
        "nav_correction_tau_s",
        "nav_reset_m",
        "nav_reset_speed_m_s",
    }
    counts = {"clock_reset_pings", "stuck_min_pings", "spike_window", "nav_reset_pings"}
    for f in fields(settings):
        v = getattr(settings, f.name)
        if (
            not math.isfinite(float(v))
            or v < 0
            or (f.name in positive and v <= 0)
            or (f.name in counts and v < 1)
        ):
            rule = "an integer >= 1" if f.name in counts else "> 0" if f.name in positive else ">= 0"
            raise SettingsError(f"screen.{f.name} must be finite and {rule}, got {v}")
    return settings


def _column_nanmedian(a: F64) -> F64:
    """``np.nanmedian(a, axis=0)`` for a few rows, without its masked-array machinery (the
    spike rule runs on every ping): NaN sorts last, so the median of each column's finite
    values sits at its middle one or two."""
    a = np.sort(a, axis=0)
    n = np.isfinite(a).sum(axis=0)
    cols = np.arange(a.shape[1])
    lo, hi = a[np.maximum(n - 1, 0) // 2, cols], a[n // 2 - (n == 0), cols]
    return np.where(n > 0, (lo + hi) / 2.0, np.nan)


class FaultEvent(NamedTuple):
    """One detected fault: when (the ping's time, s), what, how it was handled, and the size."""

    t_s: float
    kind: str
    handling: str
    detail: str


#: How each kind of fault is handled (``metrics.json`` ``faults.KIND.handling``).
HANDLING: dict[str, str] = {
    "time_backwards": "ping dropped",
    "duplicate_ping": "ping dropped",
    "clock_reset": "time re-based onto the last good time",
    "clock_jump": "time re-based onto the last good time",
    "gap": "map time update spans the gap; projection warm start dropped",
    "pose_nan": "ping dropped",
    "nav_jump": "position held continuous; the correction decays into the bias",
    "nav_implausible": "ping dropped (beyond nav_reset_m from where the navigation was)",
    "nav_reset": "map restarted at the new place, as at a new navigation segment",
    "off_dem": "ping not used: the DEM map starts at the first ping over the DEM",
    "heading_jump": "logged; heading used as navigated",
    "stuck_beam": "beam not used until its range changes",
    "range_spike": "beam not used (a short return: fish or multipath)",
}


@dataclass
class FaultLog:
    """Counts per kind (every event), the first and last time of each, and the first
    :data:`MAX_EVENTS_PER_KIND` events of each kind in full."""

    counts: dict[str, int] = field(default_factory=dict)
    first_t_s: dict[str, float] = field(default_factory=dict)
    last_t_s: dict[str, float] = field(default_factory=dict)
    events: list[FaultEvent] = field(default_factory=list)

    def add(self, t_s: float, kind: str, detail: str = "") -> None:
        self.counts[kind] = self.counts.get(kind, 0) + 1
        self.first_t_s.setdefault(kind, t_s)
        self.last_t_s[kind] = t_s
        if self.counts[kind] <= MAX_EVENTS_PER_KIND:
            self.events.append(FaultEvent(t_s, kind, HANDLING[kind], detail))

    def summary(self) -> dict[str, object]:
        """``metrics.json`` ``faults`` (without the beam counts the metrics add)."""
        return {
            "detected": {
                kind: {
                    "count": n,
                    "first_t_s": self.first_t_s[kind],
                    "last_t_s": self.last_t_s[kind],
                    "handling": HANDLING[kind],
                }
                for kind, n in sorted(self.counts.items())
            },
            "events": [e._asdict() for e in self.events],
            "events_truncated": sum(self.counts.values()) > len(self.events),
        }


class Screened(NamedTuple):
    """A ping after the screen: its time on the screen's clock, s; its position with any jump
    correction applied; its heading; its ranges with stuck beams and spikes removed (NaN)."""

    t_s: float
    position_m: F64
    heading_deg: float
    ranges_m: F64
    #: The position correction applied (3,), m (add it to the DVL position too).
    position_correction_m: F64
    #: This ping follows a gap (or a re-based clock): drop warm starts.
    after_gap: bool
    #: The navigation was reset here (``nav_reset``): restart the map as at a new segment.
    new_frame: bool = False


class PingScreen:
    """Screens pings in order (see the module docstring); ``log`` holds what it found."""

    def __init__(self, settings: ScreenSettings | None = None) -> None:
        self.s = settings or ScreenSettings()
        self.log = FaultLog()
        self.reset()
        self._last_t: float | None = None
        self._last_raw: F64 | None = None
        self._clock_offset_s = 0.0
        self._backwards_run = 0
        self._dts: deque[float] = deque(maxlen=50)  # recent ping intervals, s

    def reset(self) -> None:
        """Forget the motion state (a new navigation frame); the clock is kept."""
        self._pos: F64 | None = None
        self._vel = np.zeros(3)
        self._heading: float | None = None
        self._rate_deg_s = 0.0
        self._pos_corr = np.zeros(3)
        self._far: list[F64] = []  # pings in a row beyond nav_reset_m: their raw positions
        self._reset_anchor: F64 | None = None  # the last place, kept over a clock re-base
        self._last_ranges: F64 | None = None
        self._changed_at: F64 | None = None  # per beam: when its range last changed, s
        self._same_pings = np.zeros(0, dtype=np.int64)  # per beam: pings since then
        self._span_start: F64 | None = None  # per beam: its range when it last moved
        self._moved_at: F64 | None = None  # per beam: when it last moved, s
        self._stuck: NDArray[np.bool_] | None = None
        self._recent: deque[F64] = deque(maxlen=self.s.spike_window)  # recent pings' ranges (k,)

    @property
    def last_t_s(self) -> float | None:
        """The time of the last accepted ping on the screen's clock, s."""
        return self._last_t

    def screen(
        self, t_raw_s: float, position_m: F64, heading_deg: float, attitude_ok: bool, ranges_m: F64
    ) -> Screened | None:
        """One ping (its own time ``t_raw_s``, s; navigated position (3,), m; heading, deg;
        whether its attitude and beam directions are finite; ranges (k,), m). Returns None
        when the ping is dropped."""
        s = self.s
        last = self._last_t if self._last_t is not None else math.nan
        if not math.isfinite(t_raw_s):
            self.log.add(last, "pose_nan", f"time is not finite ({t_raw_s})")
            return None
        if not (np.isfinite(position_m).all() and math.isfinite(heading_deg) and attitude_ok):
            # Checked before the time so a dropped ping leaves the clock and its gap alone.
            self.log.add(
                t_raw_s + self._clock_offset_s, "pose_nan", "position, heading or attitude not finite"
            )
            return None
        t = t_raw_s + self._clock_offset_s
        after_gap = rebased = False
        if self._last_t is not None:
            dt = t - self._last_t
            if dt <= 0.0:
                dup = (
                    dt == 0.0
                    and self._last_raw is not None
                    and np.array_equal(ranges_m, self._last_raw, equal_nan=True)
                )
                if dup:
                    self.log.add(t, "duplicate_ping", "same time and ranges as the previous ping")
                    return None
                self._backwards_run += 1
                if self._backwards_run < s.clock_reset_pings:
                    self.log.add(self._last_t, "time_backwards", f"{dt:+.3f} s (time {t_raw_s:.3f} s)")
                    return None
                t, dt = self._rebase(t, "clock_reset", "")
                after_gap = rebased = True
            elif dt > s.clock_jump_s:
                t, dt = self._rebase(t, "clock_jump", f"{dt:.1f} s forward; ")
                after_gap = rebased = True
            elif dt > s.gap_s:
                self.log.add(t, "gap", f"{dt:.1f} s without pings")
                after_gap = True
            self._backwards_run = 0
        else:
            dt = 0.0
        if rebased:
            # The time since the last ping is unknown: no motion to judge a jump by, but the last
            # place still judges a reset (a reboot resets the clock and the navigation at once).
            self._reset_anchor = self._pos if self._pos is not None else self._reset_anchor
            self._far.clear()
            self._pos, self._heading = None, None
            self._vel, self._rate_deg_s = np.zeros(3), 0.0
        if dt > 0.0 and not rebased:
            self._dts.append(dt)
        if after_gap:
            self._recent.clear()  # the ranges before a gap say little about those after it
        raw_pos = np.asarray(position_m, dtype=float)
        reset = self._far_from_the_navigation(t, dt, raw_pos)
        if reset is None:
            return None
        if reset:
            self.reset()
            after_gap = True
        position, heading = self._navigation(t, dt, raw_pos, float(heading_deg))
        raw = np.asarray(ranges_m, dtype=float)
        ranges = np.where(raw > 0.0, raw, np.nan)  # <= 0: no bottom lock, as NaN
        ranges = self._spikes(t, self._stuck_beams(t, ranges))
        self._last_t = t
        self._last_raw = np.array(ranges_m, dtype=float)
        return Screened(t, position, heading, ranges, self._pos_corr.copy(), after_gap, new_frame=reset)

    def _far_from_the_navigation(self, t: float, dt: float, raw_pos: F64) -> bool | None:
        """False: the ping is near where the navigation was (go on); None: it is beyond
        ``nav_reset_m`` (dropped, remembered); True: ``nav_reset_pings`` such pings in a row
        agree on the new place (reset there)."""
        s = self.s
        if self._pos is not None:
            # After a gap the recent velocity says nothing (a lawnmower turned): the last place.
            predicted = self._pos + (self._vel * dt if 0.0 < dt <= s.gap_s else 0.0)
        elif self._reset_anchor is not None:
            predicted = self._reset_anchor
        else:
            return False
        miss_m = float(np.linalg.norm(raw_pos + self._pos_corr - predicted))
        # Judged with the fastest a survey vehicle moves, not the jump test's speed: a sparse
        # log (a ping a minute from an AUV at 3 m/s) is not a reset.
        if miss_m <= s.nav_reset_m + s.nav_reset_speed_m_s * max(dt, 0.0):
            self._far.clear()  # a lone far ping that returned: forgotten
            self._reset_anchor = None
            return False
        if self._far and float(np.linalg.norm(raw_pos - self._far[-1])) > s.nav_reset_m:
            self._far.clear()  # far pings that disagree with each other: start counting again
        self._far.append(raw_pos)
        if len(self._far) < s.nav_reset_pings:
            self.log.add(t, "nav_implausible", f"{miss_m:.0f} m")
            return None
        self.log.add(t, "nav_reset", f"{miss_m:.0f} m, {len(self._far)} pings agree")
        return True  # the caller resets the motion state, these counts with it

    def _rebase(self, t: float, kind: str, detail: str) -> tuple[float, float]:
        """Put this ping one median ping interval after the last good one (the clock offset
        absorbs the difference); returns its time and dt on the screen's clock."""
        assert self._last_t is not None
        step = float(np.median(self._dts)) if self._dts else 0.2
        new_t = self._last_t + step
        self._clock_offset_s += new_t - t
        self.log.add(new_t, kind, f"{detail}re-based by {new_t - t:+.3f} s")
        return new_t, step

    def _navigation(self, t: float, dt: float, raw_pos: F64, raw_heading: float) -> tuple[F64, float]:
        """Navigation jumps (corrected) and heading jumps (logged)."""
        s = self.s
        if dt > 0.0:
            self._pos_corr *= math.exp(-dt / s.nav_correction_tau_s)
        pos = raw_pos + self._pos_corr
        if self._pos is not None and dt > 0.0:
            predicted = self._pos + self._vel * dt
            miss = pos - predicted
            if float(np.linalg.norm(miss)) > s.nav_jump_m + s.nav_speed_m_s * dt:
                self._pos_corr -= miss
                pos = raw_pos + self._pos_corr
                self.log.add(t, "nav_jump", f"{float(np.linalg.norm(miss)):.1f} m")
            a = 1.0 - math.exp(-dt / s.rate_tau_s)
            self._vel += a * ((pos - self._pos) / dt - self._vel)
        self._pos = pos
        heading = raw_heading
        if self._heading is not None and dt > 0.0:
            miss_deg = float(wrap_deg(np.asarray(heading - (self._heading + self._rate_deg_s * dt))))
            if abs(miss_deg) > s.heading_jump_deg + s.heading_rate_deg_s * dt:
                self.log.add(t, "heading_jump", f"{miss_deg:+.1f} deg")
            a = 1.0 - math.exp(-dt / s.rate_tau_s)
            turn = float(wrap_deg(np.asarray(heading - self._heading)))
            self._rate_deg_s += a * (turn / dt - self._rate_deg_s)
        self._heading = heading
        return pos, heading

    def _spikes(self, t: float, ranges: F64) -> F64:
        """Short-range spikes against each beam's recent median are removed (NaN)."""
        s = self.s
        if self._recent and len(self._recent[0]) != len(ranges):
            self._recent.clear()
        out = ranges
        if len(self._recent) >= s.spike_window // 2 + 1:
            median = _column_nanmedian(np.vstack(self._recent))
            with np.errstate(invalid="ignore"):
                spike = np.isfinite(ranges) & (ranges < (1.0 - s.spike_fraction) * median)
            if spike.any():
                out = ranges.copy()
                for b in np.flatnonzero(spike):
                    self.log.add(t, "range_spike", f"beam {b} {ranges[b]:.2f} m, median {median[b]:.2f} m")
                out[spike] = np.nan
        self._recent.append(ranges)
        return out

    def _stuck_beams(self, t: float, ranges: F64) -> F64:
        """Beams frozen at one value while another beam moves are removed (NaN). A beam
        without a range (NaN) neither starts nor ends a run of equal values."""
        s = self.s
        k = len(ranges)
        finite = np.isfinite(ranges)
        if self._last_ranges is None or len(self._last_ranges) != k:
            self._last_ranges = ranges.copy()
            self._changed_at = np.full(k, t)
            self._same_pings = np.zeros(k, dtype=np.int64)
            self._stuck = np.zeros(k, dtype=bool)
            self._span_start = ranges.copy()
            self._moved_at = np.full(k, -math.inf)
            return ranges
        assert self._changed_at is not None and self._stuck is not None
        assert self._span_start is not None and self._moved_at is not None
        last = self._last_ranges
        changed = finite & ~(np.abs(ranges - last) <= s.stuck_tolerance_m)
        self._changed_at = np.where(changed, t, self._changed_at)
        self._same_pings = np.where(changed, 0, self._same_pings + finite)
        self._last_ranges = np.where(finite, ranges, last)
        # Another beam "moved" when its range left the value it had when it last moved by
        # more than stuck_other_change_m (a hovering vehicle sees no change anywhere).
        moved = finite & ~(np.abs(ranges - self._span_start) <= s.stuck_other_change_m)
        self._span_start = np.where(moved, ranges, self._span_start)
        self._moved_at = np.where(moved, t, self._moved_at)
        long_run = finite & (t - self._changed_at >= s.stuck_s) & (self._same_pings >= s.stuck_min_pings)
        # When any other beam last moved: the latest time over all beams but this one.
        order = np.argsort(self._moved_at)
        others = np.full(k, self._moved_at[order[-1]])
        others[order[-1]] = self._moved_at[order[-2]] if k > 1 else -math.inf
        stuck = long_run & (others > self._changed_at)
        for b in np.flatnonzero(stuck & ~self._stuck):
            since = float(self._changed_at[b])
            self.log.add(t, "stuck_beam", f"beam {b} at {ranges[b]:.3f} m since {since:.1f} s")
        self._stuck = np.where(finite, stuck, self._stuck)
        if not stuck.any():
            return ranges
        out = ranges.copy()
        out[stuck] = math.nan
        return out


class RecordingScreen(PingScreen):
    """A :class:`PingScreen` that keeps what it returned for each ping (``tape``), for
    :class:`ReplayedScreen`. The screen reads only the input, never the map, so every
    candidate of a knot-spacing bank sees the same screened pings: the first records them
    and the others replay them."""

    def __init__(self, settings: ScreenSettings | None = None) -> None:
        super().__init__(settings)
        #: Per ping: the screen's result and its ``last_t_s`` after it.
        self.tape: list[tuple[Screened | None, float | None]] = []

    def screen(
        self, t_raw_s: float, position_m: F64, heading_deg: float, attitude_ok: bool, ranges_m: F64
    ) -> Screened | None:
        out = super().screen(t_raw_s, position_m, heading_deg, attitude_ok, ranges_m)
        self.tape.append((out, self.last_t_s))
        return out


class ReplayedScreen(PingScreen):
    """The results a :class:`RecordingScreen` kept, returned in order for the same pings
    (its log is the recording's; a frame reset is already in the results)."""

    def __init__(self, recorded: RecordingScreen) -> None:
        super().__init__(recorded.s)
        self.log = recorded.log
        self._tape = recorded.tape
        self._i = 0
        self._replayed_last_t: float | None = None

    def reset(self) -> None:
        """Nothing to forget: the recorded results already hold the reset."""

    @property
    def last_t_s(self) -> float | None:
        return self._replayed_last_t

    def screen(
        self, t_raw_s: float, position_m: F64, heading_deg: float, attitude_ok: bool, ranges_m: F64
    ) -> Screened | None:
        if self._i >= len(self._tape):
            raise IndexError(f"the recorded screen holds {len(self._tape)} pings; ping {self._i + 1} asked")
        out, self._replayed_last_t = self._tape[self._i]
        self._i += 1
        return out
