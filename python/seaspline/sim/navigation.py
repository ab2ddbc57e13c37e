"""Navigation as on the paper's ROV (sec. 4.1): USBL fixes (1 Hz, metres of noise,
occasional gross outliers) fused with DVL bottom-track velocity by a complementary filter.
Only east/north are fused; depth comes from the pressure sensor."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class NavConfig:
    """USBL and fusion settings."""

    usbl_rate_hz: float = 1.0
    usbl_sigma_m: float = 3.0
    usbl_outlier_prob: float = 0.02
    usbl_outlier_m: float = 25.0
    velocity_sigma_m_s: float = 0.01
    #: Complementary-filter time constant: the DVL dead reckoning is trusted at periods
    #: shorter than this, USBL at longer ones.
    time_constant_s: float = 60.0
    #: Fixes farther than this many USBL sigmas from the estimate are rejected.
    gate_sigmas: float = 4.0


def usbl_fixes(t_s: F64, true_en: F64, cfg: NavConfig, rng: np.random.Generator) -> tuple[F64, F64]:
    """USBL fix times (m,) and east/north fixes (m, 2) with noise and gross outliers."""
    period = 1.0 / cfg.usbl_rate_hz
    t_fix = np.arange(t_s[0], t_s[-1], period)
    en = np.column_stack([np.interp(t_fix, t_s, true_en[:, 0]), np.interp(t_fix, t_s, true_en[:, 1])])
    en += cfg.usbl_sigma_m * rng.standard_normal(en.shape)
    bad = rng.uniform(size=len(t_fix)) < cfg.usbl_outlier_prob
    angle = rng.uniform(0, 2 * np.pi, bad.sum())
    en[bad] += cfg.usbl_outlier_m * np.column_stack([np.cos(angle), np.sin(angle)])
    return t_fix, en


class ComplementaryFilter:
    """The causal east/north fusion of :func:`complementary_filter`, one step at a time (the
    live loop's ``--nav usbl``): :meth:`advance` integrates a velocity, :meth:`fix` pulls
    toward a fix within the gate with gain min(1, fix period / time constant)."""

    def __init__(self, cfg: NavConfig, start_en: F64) -> None:
        self.x = np.asarray(start_en, dtype=float).copy()
        self.gain = min(1.0, (1.0 / cfg.usbl_rate_hz) / cfg.time_constant_s)
        self.gate_m = cfg.gate_sigmas * cfg.usbl_sigma_m * np.sqrt(2.0)
        self.accepted = 0
        self.rejected = 0

    def advance(self, velocity_en_m_s: F64, dt_s: float) -> F64:
        """Move by ``velocity_en_m_s`` (2,) for ``dt_s`` s; the new estimate (2,), m."""
        self.x = np.asarray(self.x + np.asarray(velocity_en_m_s, dtype=float) * dt_s, dtype=float)
        return self.x

    def fix(self, fix_en_m: F64) -> bool:
        """Take a fix (2,), m; False (and counted) when it is outside the gate."""
        innovation = np.asarray(fix_en_m) - self.x
        if np.hypot(*innovation) <= self.gate_m:
            self.x = self.x + self.gain * innovation
            self.accepted += 1
            return True
        self.rejected += 1
        return False


def complementary_filter(
    t_s: F64, velocity_en: F64, t_fix: F64, fixes_en: F64, cfg: NavConfig, start_en: F64
) -> F64:
    """Fused east/north (n, 2): integrate velocity (trapezoidal between samples), pull toward
    each accepted fix with gain dt_fix / tau (a first-order complementary filter)."""
    out = np.empty((len(t_s), 2))
    f = ComplementaryFilter(cfg, start_en)
    k_fix = 0
    out[0] = f.x
    for i in range(1, len(t_s)):
        f.advance(0.5 * (velocity_en[i - 1] + velocity_en[i]), t_s[i] - t_s[i - 1])
        while k_fix < len(t_fix) and t_fix[k_fix] <= t_s[i]:
            f.fix(fixes_en[k_fix])
            k_fix += 1
        out[i] = f.x
    return out


#: How fast the direction of a dead reckoning's velocity error turns, rad / sqrt(s): 30 deg
#: per sqrt(hour), so the error grows close to linearly with the distance run over a dive.
DRIFT_TURN_RAD_PER_SQRT_S = np.radians(30.0) / 60.0


def dead_reckoning(
    t_s: F64,
    velocity_en_m_s: F64,
    start_en_m: F64,
    drift_percent: float,
    rng: np.random.Generator,
) -> F64:
    """East/north (n, 2), m, of a DVL-aided dead reckoning without USBL: the measured velocity
    (n, 2), m/s, integrated (trapezoidal) from ``start_en_m`` (2,), plus a velocity error of
    ``drift_percent`` % of the speed whose direction starts uniform and turns slowly
    (:data:`DRIFT_TURN_RAD_PER_SQRT_S`): heading and scale-factor errors of a DVL-aided
    inertial navigation, so the position error grows by about ``drift_percent`` % of the
    distance run."""
    if not (np.isfinite(drift_percent) and drift_percent >= 0.0):
        raise ValueError(f"drift_percent must be finite and >= 0, got {drift_percent}")
    dt = np.diff(t_s)
    angle = rng.uniform(0.0, 2.0 * np.pi) + np.concatenate(
        [[0.0], np.cumsum(DRIFT_TURN_RAD_PER_SQRT_S * np.sqrt(dt) * rng.standard_normal(len(dt)))]
    )
    speed = np.hypot(velocity_en_m_s[:, 0], velocity_en_m_s[:, 1])
    error = (drift_percent / 100.0) * speed[:, None] * np.column_stack([np.cos(angle), np.sin(angle)])
    v = velocity_en_m_s + error
    steps = 0.5 * (v[1:] + v[:-1]) * dt[:, None]
    run = np.vstack([np.zeros((1, 2)), np.cumsum(steps, axis=0)])
    out: F64 = np.asarray(start_en_m, dtype=float)[None, :] + run
    return out
