"""The SURFTRAK model of :mod:`seaspline.live.ardusub_vertical` flown over a real dive's seafloor
(docs/results.md "ArduSub's vertical model against a real BlueROV2 log"): the seafloor under
the vehicle is the log's inertial altitude (CTUN ``Alt``) less its rangefinder reading (RFND),
no tilt correction, as ArduSub's own. The model starts at the segment's start at the logged
altitude and climb rate, and each logged reading becomes a DISTANCE_SENSOR of the model's own
height over that seafloor, at the reading's time; the model's height, terrain offset and
rangefinder target are sampled at the CTUN times and compared with the logged ones.
"""

from __future__ import annotations

from dataclasses import replace
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from seaspline.live.ardusub_vertical import PITCH_270, ArduSubVertical, VerticalParams
from seaspline.live.dataflash_log import DataflashLog

__all__ = ["SURFTRAK", "Replay", "fit_params", "replay_surftrak", "seafloor_up_m"]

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
