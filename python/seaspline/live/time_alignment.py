"""A DVL ping placed with the vehicle's pose *at its time of validity*, not at its arrival
(docs/live.md "Time alignment").

A Water Linked A50's velocity report arrives about 0.3 s after the ping it describes; a
vehicle turning at 10 deg/s has turned 3 deg by then. The live loop keeps the vehicle's
recent attitude and position on the autopilot's boot clock (:class:`PoseHistory`, from the
``time_boot_ms`` of ATTITUDE and LOCAL_POSITION_NED) and maps each ping's time of validity
onto that clock (:class:`PingClock`), by the first of:

1. ``dvl-clock``: the DVL's own ``time_of_validity`` (Unix) through the autopilot's
   SYSTEM_TIME (``time_unix_usec`` against ``time_boot_ms``), when both clocks agree to within
   :data:`CLOCK_AGREEMENT_S` (an A50 whose clock was never set is years off; then 2.);
2. ``dvl-latency``: the DVL's ``time_of_validity`` plus the boot clock's offset from the
   DVL's, taken as the smallest (boot time at arrival - ``time_of_transmission``) over the
   history, so the ping delayed least sets it and the others' jitter does not;
3. ``configured``: the boot time at arrival less ``latency_s`` (``live --dvl-latency-s``, a
   measured offset for a DVL that reports neither, such as json_v1 firmware or PD0).

The boot time at arrival is that of the pose message delayed least over the history plus the
monotonic time since, at the boot clock's rate measured over the history (1 on a vehicle; a simulation
run faster than real time runs its clock faster). The link's own delay, milliseconds on a
tether, is not corrected.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Literal, NamedTuple

NAN = math.nan
#: The DVL's Unix clock and the autopilot's SYSTEM_TIME must agree this well to be used, s.
CLOCK_AGREEMENT_S = 5.0
#: The pose history's length, s of boot time (a ping older than this gets the oldest pose).
HISTORY_S = 20.0
#: At most this many samples of each kind (memory flat whatever the message rate).
HISTORY_SAMPLES = 4096
#: A DVL clock that jumps back by more than this, s, restarts the ``dvl-latency`` offset.
CLOCK_STEP_S = 1.0

AlignMode = Literal["dvl-clock", "dvl-latency", "configured", "unaligned"]


class PoseAt(NamedTuple):
    """The pose interpolated at a boot time: (east, north, up) m, (heading, pitch, roll) deg,
    and whether the time lay inside the history (else the nearest end was held)."""

    pose: tuple[float, float, float, float, float, float]
    inside: bool


def _interp(
    samples: deque[tuple[float, ...]], t_s: float, angle: tuple[bool, ...]
) -> tuple[tuple[float, ...], bool]:
    """Linear interpolation of ``samples`` [(t, values...)] at ``t_s``; ``angle`` marks values in
    degrees interpolated the short way round (heading)."""
    if not samples:
        return (NAN,) * len(angle), False
    if t_s <= samples[0][0]:
        return samples[0][1:], t_s == samples[0][0]
    if t_s >= samples[-1][0]:
        return samples[-1][1:], t_s == samples[-1][0]
    lo, hi = 0, len(samples) - 1
    while hi - lo > 1:  # bisect: a deque has O(1) access near the ends, O(n/64) inside
        mid = (lo + hi) // 2
        if samples[mid][0] <= t_s:
            lo = mid
        else:
            hi = mid
    a, b = samples[lo], samples[hi]
    w = (t_s - a[0]) / (b[0] - a[0])
    out = []
    for k, is_angle in enumerate(angle, start=1):
        if is_angle:
            d = (b[k] - a[k] + 180.0) % 360.0 - 180.0
            out.append((a[k] + w * d) % 360.0)
        else:
            out.append(a[k] + w * (b[k] - a[k]))
    return tuple(out), True


class PoseHistory:
    """The vehicle's attitude and position over the last :data:`HISTORY_S` s of its boot clock.

    Samples must arrive in boot-time order per kind; an older or repeated time is ignored (a
    reordered UDP datagram), and a boot time far before the latest (an autopilot reboot)
    clears the history.
    """

    def __init__(self) -> None:
        self._attitude: deque[tuple[float, ...]] = deque(maxlen=HISTORY_SAMPLES)
        self._position: deque[tuple[float, ...]] = deque(maxlen=HISTORY_SAMPLES)
        #: (boot s, monotonic s) of the latest pose message.
        self.latest: tuple[float, float] = (NAN, NAN)
        #: (boot s, monotonic s) of the newest sample when each was added, for the boot clock's
        #: rate (1 on a vehicle; a sped-up simulation's boot clock runs faster).
        self._clock: deque[tuple[float, float]] = deque(maxlen=HISTORY_SAMPLES)

    def _add(self, samples: deque[tuple[float, ...]], row: tuple[float, ...], t_receive_s: float) -> None:
        t = row[0]
        if samples and t < samples[-1][0] - HISTORY_S:
            # The boot clock went back: the autopilot rebooted, its old poses are of no use.
            self._attitude.clear()
            self._position.clear()
            self._clock.clear()
            self.latest = (NAN, NAN)
        elif samples and t <= samples[-1][0]:
            return
        samples.append(row)
        while samples[0][0] < t - HISTORY_S:
            samples.popleft()
        if not t < self.latest[0]:  # (NaN compares false: the first sample sets it)
            self.latest = (t, t_receive_s)
            self._clock.append(self.latest)
            while self._clock[0][0] < t - HISTORY_S:
                self._clock.popleft()

    def add_attitude(
        self, t_boot_s: float, heading_deg: float, pitch_deg: float, roll_deg: float, t_receive_s: float
    ) -> None:
        """An ATTITUDE sample at boot time ``t_boot_s`` (received at monotonic ``t_receive_s``)."""
        self._add(self._attitude, (t_boot_s, heading_deg, pitch_deg, roll_deg), t_receive_s)

    def add_position(
        self, t_boot_s: float, east_m: float, north_m: float, up_m: float, t_receive_s: float
    ) -> None:
        """A LOCAL_POSITION_NED sample (as ENU metres) at boot time ``t_boot_s``."""
        self._add(self._position, (t_boot_s, east_m, north_m, up_m), t_receive_s)

    def boot_rate(self) -> float:
        """Boot-clock seconds per monotonic second over the history (1 until it spans 1 s):
        the slope between the least-delayed pose message of its first half and that of its
        second (the end samples' own delays would tilt it by their jitter over the span)."""
        clock = self._clock
        if len(clock) < 2:
            return 1.0
        (b0, m0), (b1, m1) = clock[0], clock[-1]
        if m1 - m0 < 1.0:
            return 1.0
        crude = (b1 - b0) / (m1 - m0)
        split = 0.5 * (m0 + m1)
        first = [(b, m) for b, m in clock if m < split]
        second = [(b, m) for b, m in clock if m >= split]
        if first and second:
            # The least-delayed is the one furthest ahead of the crude line.
            b0, m0 = max(first, key=lambda bm: bm[0] - crude * (bm[1] - m1))
            b1, m1 = max(second, key=lambda bm: bm[0] - crude * (bm[1] - m1))
        rate = (b1 - b0) / (m1 - m0) if m1 - m0 > 0.5 else crude
        return min(max(rate, 0.01), 100.0)

    def clock_line(self) -> tuple[float, float, float]:
        """The boot clock against the monotonic one, ``(boot_s, mono_s, rate)``: boot time
        ``boot_s + rate * (t - mono_s)`` at monotonic ``t`` (NaN before any pose). Through the
        pose message that arrived soonest after it was stamped: one delayed by the link or the
        topside computer's scheduler would otherwise set the clock late."""
        boot, mono = self.latest
        rate = self.boot_rate()
        # Each sample's boot time ahead of the latest's line; the least-delayed is the largest.
        lead = max((b - boot) - rate * (m - mono) for b, m in self._clock) if self._clock else 0.0
        return boot + max(lead, 0.0), mono, rate

    def boot_at(self, t_monotonic_s: float) -> float:
        """The autopilot's boot time at monotonic ``t_monotonic_s``, s (NaN before any pose),
        on :meth:`clock_line`."""
        boot, mono, rate = self.clock_line()
        return boot + rate * (t_monotonic_s - mono)

    def at(self, t_boot_s: float) -> PoseAt:
        """The pose at boot time ``t_boot_s``, interpolated (heading the short way round)."""
        pos, p_in = _interp(self._position, t_boot_s, (False, False, False))
        att, a_in = _interp(self._attitude, t_boot_s, (True, False, False))
        return PoseAt((pos[0], pos[1], pos[2], att[0], att[1], att[2]), p_in and a_in)


class PingClock:
    """Maps a ping's time of validity onto the autopilot's boot clock (module docstring).

    Parameters
    ----------
    latency_s : float
        The configured DVL latency, s: validity = arrival - ``latency_s`` when the DVL gives
        neither a usable clock nor its own transmission delay.
    """

    def __init__(self, latency_s: float = 0.0) -> None:
        if not (math.isfinite(latency_s) and 0.0 <= latency_s < 10.0):
            raise ValueError(f"DVL latency {latency_s} s: expected 0 <= latency < 10 s")
        self.latency_s = latency_s
        #: Pings placed by each rule.
        self.counts: dict[AlignMode, int] = {}
        #: (monotonic s at arrival, the DVL's time of transmission, Unix s) of recent pings,
        #: for the ``dvl-latency`` rule's least-delayed offset.
        self._arrivals: deque[tuple[float, float]] = deque(maxlen=HISTORY_SAMPLES)

    def _dvl_to_boot_s(self, history: PoseHistory, t_receive_s: float, t_transmission_unix_s: float) -> float:
        """The boot clock less the DVL's, s: over the last :data:`HISTORY_S` s, the smallest
        (boot time at arrival - time of transmission), i.e. that of the ping delayed least on
        its way (each arrival carries the link's and the scheduler's jitter, tens of ms on a
        busy topside computer). The arrivals are put on the boot clock as it is known now, so
        a rate learnt late (a sped-up simulation's) corrects the earlier ones. A DVL clock set
        back by more than :data:`CLOCK_STEP_S` restarts it."""
        boot, mono, rate = history.clock_line()
        arrivals = self._arrivals
        arrivals.append((t_receive_s, t_transmission_unix_s))
        while (
            arrivals
            and boot + rate * (arrivals[0][0] - mono) < boot + rate * (t_receive_s - mono) - HISTORY_S
        ):
            arrivals.popleft()
        offsets = [boot + rate * (m - mono) - tot for m, tot in arrivals]
        if offsets[-1] > min(offsets) + CLOCK_STEP_S:
            arrivals.clear()
            arrivals.append((t_receive_s, t_transmission_unix_s))
            return offsets[-1]
        return min(offsets)

    def validity_boot_s(
        self,
        history: PoseHistory,
        unix_minus_boot_s: float,
        t_receive_s: float,
        t_validity_unix_s: float,
        t_transmission_unix_s: float,
    ) -> tuple[float, AlignMode]:
        """The ping's time of validity on the boot clock and the rule that placed it (NaN and
        ``unaligned`` before any pose arrived). ``unix_minus_boot_s``: the autopilot's
        SYSTEM_TIME ``time_unix_usec - time_boot_ms``, s (NaN: none, or its clock unset)."""
        boot_now = history.boot_at(t_receive_s)
        if not math.isfinite(boot_now):
            mode: AlignMode = "unaligned"
            t = NAN
        elif (
            math.isfinite(unix_minus_boot_s)
            and math.isfinite(t_validity_unix_s)
            and abs(t_validity_unix_s - unix_minus_boot_s - boot_now) < CLOCK_AGREEMENT_S
        ):
            mode, t = "dvl-clock", t_validity_unix_s - unix_minus_boot_s
        elif (
            math.isfinite(t_validity_unix_s)
            and math.isfinite(t_transmission_unix_s)
            and 0.0 <= t_transmission_unix_s - t_validity_unix_s < 10.0
        ):
            offset = self._dvl_to_boot_s(history, t_receive_s, t_transmission_unix_s)
            mode, t = "dvl-latency", t_validity_unix_s + offset
        else:
            mode, t = "configured", boot_now - self.latency_s
        self.counts[mode] = self.counts.get(mode, 0) + 1
        return t, mode
