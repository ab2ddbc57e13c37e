"""The SURFTRAK model of :mod:`seaspline.live.ardusub_vertical` flown over a real dive's seafloor
(docs/results.md "ArduSub's vertical model against a real BlueROV2 log"): the seafloor under
the vehicle is the log's inertial altitude (CTUN ``Alt``) less its rangefinder reading (RFND),
no tilt correction, as ArduSub's own. The model starts at the segment's start at the logged
altitude and climb rate, and each logged reading becomes a DISTANCE_SENSOR of the model's own
height over that seafloor, at the reading's time; the model's height, terrain offset and
rangefinder target are sampled at the CTUN times and compared with the logged ones.

``python -m seaspline.live.ardusub_log_replay LOG.BIN`` prints the numbers of docs/results.md:
the log's summary, what the vehicle did (:func:`log_measurements`), and the replays at the
defaults, at the parameters before the fit and fitted afresh.
"""

from __future__ import annotations

import sys
from dataclasses import replace
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from seaspline.live.ardusub_vertical import PITCH_270, ArduSubVertical, VerticalParams
from seaspline.live.dataflash_log import DataflashLog, mode_segments, read_dataflash, summary

__all__ = [
    "SURFTRAK",
    "Replay",
    "fit_params",
    "lag_s",
    "log_measurements",
    "replay_surftrak",
    "seafloor_up_m",
]

F64 = NDArray[np.float64]

#: ArduSub's SURFTRAK mode number.
SURFTRAK = 21


class Replay(NamedTuple):
    """One replay, at the log's CTUN times ``t_s`` within the segment: the model's height,
    filtered range, terrain offset (shaped) and rangefinder target against the log's (m, up)."""

    t_s: F64
    model_up_m: F64
    log_up_m: F64
    model_filtered_range_m: F64
    log_filtered_range_m: F64
    model_terrain_m: F64
    log_terrain_m: F64
    model_target_m: F64
    log_target_m: F64
    #: Readings fed.
    readings: int
    #: What the model would have sent as STATUSTEXT (the log's are ``DataflashLog.texts``).
    texts: list[str]

    def depth_rms_m(self) -> float:
        """RMS of the model's height less the log's, m."""
        return float(np.sqrt(np.mean((self.model_up_m - self.log_up_m) ** 2)))


def seafloor_up_m(log: DataflashLog) -> tuple[F64, F64]:
    """The seafloor's height under the vehicle at each RFND time (s, m up): CTUN ``Alt``
    interpolated to the reading's time less the reading (Good readings only)."""
    r, c = log.rangefinder, log.ctun
    good = r.status == 4
    t = r.t_s[good]
    return t, np.interp(t, c.t_s, c.alt_m) - r.distance_m[good]


def replay_surftrak(
    log: DataflashLog,
    t0_s: float,
    t1_s: float,
    params: VerticalParams | None = None,
    target_m: float | None = None,
) -> Replay:
    """Fly the SURFTRAK model from ``t0_s`` to ``t1_s`` over the log's seafloor.

    Parameters
    ----------
    log : DataflashLog
    t0_s, t1_s : float
        The segment (a SURFTRAK entry and its end, :func:`~seaspline.live.dataflash_log.mode_segments`).
    params : VerticalParams, optional
    target_m : float, optional
        The rangefinder target once set (the pilot's or a script's); None: the log's CTUN
        ``DSAlt`` at the segment's middle.

    Returns
    -------
    Replay
    """
    c = log.ctun
    if target_m is None:
        target_m = float(np.interp(0.5 * (t0_s + t1_s), c.t_s, c.range_target_m))
    t_floor, floor = seafloor_up_m(log)
    model = ArduSubVertical("surftrak", float(np.interp(t0_s, c.t_s, c.alt_m)), t0_s, params, target_m)
    model.ctrl.vel_m_s = model.ctrl.vel_demand_m_s = float(np.interp(t0_s, c.t_s, c.climb_m_s))
    keep = (c.t_s >= t0_s) & (c.t_s <= t1_s)
    t_out = c.t_s[keep]
    up, filt, terrain, target = (np.empty(t_out.size) for _ in range(4))
    k_floor = int(np.searchsorted(t_floor, t0_s))
    readings = 0
    for i, t in enumerate(t_out):
        while k_floor < t_floor.size and t_floor[k_floor] <= t:
            tr = float(t_floor[k_floor])
            model.advance(tr)
            model.distance_sensor(tr, round((model.up_m - float(floor[k_floor])) * 100.0), 0, 0, PITCH_270)
            readings += 1
            k_floor += 1
        model.advance(float(t))
        up[i] = model.up_m
        filt[i] = model.state.alt_filt_m
        terrain[i] = model.ctrl.terrain_m
        target[i] = model.rangefinder_target_m
    if log.psot is not None:  # AC_PosControl's shaped offset, positive down
        log_terrain = -np.interp(t_out, log.psot.t_s, log.psot.offset_m)
    else:  # its target, the rangefinder's terrain offset
        log_terrain = c.terrain_m[keep]
    return Replay(
        t_s=t_out,
        model_up_m=up,
        log_up_m=c.alt_m[keep],
        model_filtered_range_m=filt,
        log_filtered_range_m=c.alt_m[keep] - c.terrain_m[keep],
        model_terrain_m=terrain,
        log_terrain_m=log_terrain,
        model_target_m=target,
        log_target_m=c.range_target_m[keep],
        readings=readings,
        texts=list(model.texts),
    )


def fit_params(
    log: DataflashLog,
    t0_s: float,
    t1_s: float,
    names: tuple[str, ...] = ("pos_p_1_s", "velocity_tau_s"),
    base: VerticalParams | None = None,
) -> tuple[VerticalParams, float]:
    """The ``names`` of :class:`VerticalParams` that minimise the replay's depth RMS (Nelder-Mead
    on their logarithms, from ``base``'s values: a closed loop's error is not convex in its
    gains, so start near a grid's best); returns the parameters and the RMS (m)."""
    from scipy.optimize import minimize

    base = base or VerticalParams()
    x0 = np.log([float(getattr(base, n)) for n in names])

    def cost(x: F64) -> float:
        p = replace(base, **{n: float(v) for n, v in zip(names, np.exp(x), strict=True)})
        return replay_surftrak(log, t0_s, t1_s, p).depth_rms_m()

    # The simplex's first steps are 20 % of each value (scipy's default, 5 % or 0.00025 at
    # zero, is a step of nothing from log(1.0) = 0).
    simplex = np.vstack([x0, x0 + np.log(1.2) * np.eye(x0.size)])
    res = minimize(
        cost,
        x0,
        method="Nelder-Mead",
        options={"initial_simplex": simplex, "xatol": 1e-4, "fatol": 1e-7, "maxiter": 400},
    )
    best = replace(base, **{n: float(v) for n, v in zip(names, np.exp(res.x), strict=True)})
    return best, float(res.fun)


def lag_s(t_s: F64, x: F64, y: F64, max_lag_s: float = 6.0) -> tuple[float, float]:
    """How long ``y`` trails ``x`` (both sampled at ``t_s``, evenly): the lag of the greatest
    correlation, s, and that correlation."""
    dt = float(np.median(np.diff(t_s)))
    x, y = x - x.mean(), y - y.mean()
    corr = [float(np.corrcoef(x[: x.size - n], y[n:])[0, 1]) for n in range(round(max_lag_s / dt))]
    best = int(np.argmax(corr))
    return best * dt, corr[best]


def log_measurements(log: DataflashLog, t0_s: float, t1_s: float) -> dict[str, float]:
    """What the logged vehicle did between ``t0_s`` and ``t1_s``: the greatest vertical speed
    (m/s, PSCD) and acceleration (m/s^2, PSCD's), the rangefinder's record rate and how often
    its reading changed (Hz), the position gain (the target velocity less the desired and the
    terrain offset's velocities, over the position error; PSCD and PSOT), how long the
    velocity trails the target velocity and the height the seafloor under it (s)."""
    out: dict[str, float] = {}
    r = log.rangefinder
    k = (r.t_s >= t0_s) & (r.t_s <= t1_s)
    out["rfnd_record_hz"] = float((k.sum() - 1) / (r.t_s[k][-1] - r.t_s[k][0]))
    changes = np.flatnonzero(np.abs(np.diff(r.distance_m[k])) > 1e-6)
    out["rfnd_change_hz"] = float(changes.size / (r.t_s[k][-1] - r.t_s[k][0]))
    c = log.ctun
    kc = (c.t_s >= t0_s) & (c.t_s <= t1_s)
    t_floor, floor = seafloor_up_m(log)
    out["seafloor_to_height_lag_s"], out["seafloor_to_height_r"] = lag_s(
        c.t_s[kc], np.interp(c.t_s[kc], t_floor, floor), c.alt_m[kc]
    )
    if log.pscd is not None:
        d = log.pscd
        kd = (d.t_s >= t0_s) & (d.t_s <= t1_s)
        out["max_speed_m_s"] = float(np.abs(d.vel_m_s[kd]).max())
        out["max_accel_m_s2"] = float(np.abs(d.acc_m_s2[kd]).max())
        out["velocity_lag_s"], out["velocity_lag_r"] = lag_s(
            d.t_s[kd], d.target_vel_m_s[kd], d.vel_m_s[kd], 3.0
        )
        if log.psot is not None:
            error = d.target_m[kd] - d.pos_m[kd]
            feed_forward = d.desired_vel_m_s[kd] + np.interp(d.t_s[kd], log.psot.t_s, log.psot.vel_m_s)
            own = d.target_vel_m_s[kd] - feed_forward
            out["pos_p_1_s"] = float(np.sum(own * error) / np.sum(error * error))
    return out


def main(argv: list[str] | None = None) -> int:
    """Print the log's calibration numbers (module docstring)."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m seaspline.live.ardusub_log_replay LOG.BIN", file=sys.stderr)
        return 2
    log = read_dataflash(args[0])
    print(summary(log))
    before = replace(VerticalParams(), pos_p_1_s=1.0, velocity_tau_s=0.3)
    for mode, t0, t1 in mode_segments(log):
        if t1 - t0 < 10.0:
            continue
        m = log_measurements(log, t0, t1)
        print(f"mode {mode} {t0:.1f}-{t1:.1f} s: " + ", ".join(f"{k} {v:.3f}" for k, v in m.items()))
        if mode not in (SURFTRAK, 4):  # GUIDED (4) above terrain: replayed as SURFTRAK, for comparison
            continue
        t_floor, floor = seafloor_up_m(log)
        for name, p in (("the defaults", VerticalParams()), ("1.0 /s, 0.3 s (before the fit)", before)):
            rp = replay_surftrak(log, t0, t1, p)
            lag, _ = lag_s(rp.t_s, np.interp(rp.t_s, t_floor, floor), rp.model_up_m)
            rms_mm = 1e3 * rp.depth_rms_m()
            print(f"  replayed as SURFTRAK at {name}: depth RMS {rms_mm:.1f} mm, lag {lag:.1f} s")
    for _, t0, t1 in mode_segments(log, SURFTRAK):
        fitted, rms_fit = fit_params(log, t0, t1)
        print(
            f"SURFTRAK {t0:.1f}-{t1:.1f} s fitted from the defaults: pos_p_1_s {fitted.pos_p_1_s:.3f}, "
            f"velocity_tau_s {fitted.velocity_tau_s:.3f}, depth RMS {1e3 * rms_fit:.1f} mm"
        )
        mid = 0.5 * (t0 + t1)
        for (a0, a1), (b0, b1) in (((t0, mid), (mid, t1)), ((mid, t1), (t0, mid))):
            half, rms_half = fit_params(log, a0, a1)
            other = replay_surftrak(log, b0, b1, half).depth_rms_m()
            old = replay_surftrak(log, b0, b1, before).depth_rms_m()
            print(
                f"  fitted on {a0:.1f}-{a1:.1f} s: {half.pos_p_1_s:.3f} /s, {half.velocity_tau_s:.3f} s, "
                f"{1e3 * rms_half:.1f} mm; on {b0:.1f}-{b1:.1f} s {1e3 * other:.1f} mm "
                f"(before the fit {1e3 * old:.1f} mm)"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
