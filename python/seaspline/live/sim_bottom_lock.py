"""The simulated DVL's bottom lock, and how it is lost.

:class:`BottomLock` takes a ping's slant ranges and drops those a DVL would not get: the beams
further than :data:`MAX_BEAM_ANGLE_DEG` from the vertical at the vehicle's attitude (a grazing
echo), every beam during a ``lock_loss`` event (the tether across the beams), and random beams
in the bubble clouds that pass under the DVL at random; the altitude is then the valid beams'.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from seaspline.frames import beam_directions_world, beam_vectors_body
from seaspline.io.waterlinked import A50_BEAMS

F64 = NDArray[np.float64]
#: A beam further than this from the vertical loses bottom lock (grazing echo), deg: an
#: assumption (the A50's beams are 22.5 deg from its axis; past about 25 deg of pitch or roll
#: the outer beam loses the bottom).
MAX_BEAM_ANGLE_DEG = 47.5
#: A bubble cloud under the DVL lasts this long, s (uniform), and drops each beam of each
#: ping in it with this probability.
BUBBLE_S = (0.5, 2.0)
BUBBLE_DROP = 0.6


class BottomLock:
    """The A50's bottom lock (see the module docstring), its random draws from ``rng``.

    Parameters
    ----------
    rng : numpy.random.Generator
        The simulated vehicle's generator (the bubbles draw from it, in turn with the rest).
    bubbles_per_min : float
        Bubble clouds under the DVL, at random (Poisson) this many a minute.
    """

    def __init__(self, rng: np.random.Generator, bubbles_per_min: float) -> None:
        if not (math.isfinite(bubbles_per_min) and bubbles_per_min >= 0.0):
            raise ValueError(f"bubbles per minute {bubbles_per_min}: expected >= 0")
        #: Bubble clouds under the DVL, at random (Poisson) this many a minute.
        self.bubbles_per_min = bubbles_per_min
        self._bubble_until_s = -math.inf
        #: Pings sent with beams lost: by the beam angle, the lock_loss events, the bubbles.
        self.lost = {"beam_angle": 0, "lock_loss": 0, "bubbles": 0}
        self._rng = rng
        self._body_cache: tuple[float, F64] | None = None

    def _mounted_body(self, rotation_deg: float) -> F64:
        """The A50's beams (4, 3) in the body frame, turned by ``rotation_deg`` (kept while
        the rotation does not change: it is needed on every report)."""
        if self._body_cache is None or self._body_cache[0] != rotation_deg:
            body = beam_vectors_body(
                [b.azimuth_deg + rotation_deg for b in A50_BEAMS], [b.tilt_deg for b in A50_BEAMS]
            )
            self._body_cache = (rotation_deg, body)
        return self._body_cache[1]

    def apply(
        self,
        t_s: float,
        attitude_deg: tuple[float, float, float],
        ranges_m: list[float],
        altitude_m: float,
        *,
        rotation_deg: float,
        prev_t_s: float | None,
        lock_loss: bool,
    ) -> tuple[list[float], float]:
        """Bottom lock as it is lost: beams past :data:`MAX_BEAM_ANGLE_DEG` from the vertical at
        this attitude, every beam during a ``lock_loss`` event, random beams in a bubble cloud.
        The altitude is the valid beams' (NaN without). ``rotation_deg`` is the DVL's rotation
        clockwise from the bow, ``prev_t_s`` the last step's simulated time (None at the first),
        ``lock_loss`` whether a ``lock_loss`` event is in force."""
        h, p, r = (np.array([x]) for x in attitude_deg)
        down = -beam_directions_world(h, p, r, self._mounted_body(rotation_deg))[0][:, 2]
        out = list(ranges_m)
        steep = down < math.cos(math.radians(MAX_BEAM_ANGLE_DEG))
        if steep.any():
            self.lost["beam_angle"] += 1
            out = [math.nan if steep[k] else x for k, x in enumerate(out)]
        if lock_loss:
            self.lost["lock_loss"] += 1
            out = [math.nan] * len(out)
        if self.bubbles_per_min > 0.0 and prev_t_s is not None:
            dt = max(0.0, t_s - prev_t_s)
            if t_s >= self._bubble_until_s and self._rng.random() < 1.0 - math.exp(
                -dt * self.bubbles_per_min / 60.0
            ):
                self._bubble_until_s = t_s + float(self._rng.uniform(*BUBBLE_S))
            if t_s < self._bubble_until_s:
                self.lost["bubbles"] += 1
                out = [math.nan if self._rng.random() < BUBBLE_DROP else x for x in out]
        if out == list(ranges_m) or all(map(math.isfinite, out)):
            return out, altitude_m
        ok = [(x, d) for x, d in zip(out, down, strict=True) if math.isfinite(x)]
        altitude = sum(x * d for x, d in ok) / len(ok) if ok else math.nan
        return out, altitude
