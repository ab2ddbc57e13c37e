"""Heading control of a 4-DOF ROV (paper table 1: the heading loop tracks the algorithm's
command while depth and altitude are held).

Yaw model: (I_z + added mass) r' = tau - d1 r - d2 |r| r, tau limited by the thrusters.
Default parameters are an order-of-magnitude model of a 2-3 t work-class ROV such as MBARI's
Ventana (no published identification is used): yaw inertia with added mass 1500 kg m^2,
linear and quadratic yaw damping 300 N m s and 1500 N m s^2, and a 600 N m yaw torque limit
(two 1 kN lateral thrusters about 0.3 m off the centre line). The PD gains give a critically
damped loop with a natural frequency of about 0.3 rad/s, slow enough for the torque limit on
steps of tens of degrees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from seaspline.frames import wrap_deg


@dataclass(frozen=True)
class YawParams:
    """Yaw dynamics of the vehicle."""

    inertia_kg_m2: float = 1500.0
    damping_linear_nm_s: float = 300.0
    damping_quadratic_nm_s2: float = 1500.0
    max_torque_nm: float = 600.0


@dataclass(frozen=True)
class PdGains:
    """Heading PD gains: torque per degree of error and per degree/second of yaw rate."""

    kp_nm_per_deg: float = 2.4
    kd_nm_per_deg_s: float = 12.0


@dataclass
class YawState:
    heading_deg: float
    rate_deg_s: float = 0.0


class HeadingPD:
    """PD heading controller with angle wrap (always turns the short way) and saturation."""

    def __init__(self, gains: PdGains = PdGains(), params: YawParams = YawParams()) -> None:
        self.gains, self.params = gains, params

    def torque(self, command_deg: float, state: YawState) -> float:
        """Yaw torque (N m) toward ``command_deg``; NaN commands hold the current heading."""
        if not math.isfinite(command_deg):
            command_deg = state.heading_deg
        err = wrap_deg(command_deg - state.heading_deg)
        tau = self.gains.kp_nm_per_deg * err - self.gains.kd_nm_per_deg_s * state.rate_deg_s
        lim = self.params.max_torque_nm
        return max(-lim, min(lim, tau))


def step_yaw(state: YawState, torque_nm: float, dt_s: float, params: YawParams = YawParams()) -> YawState:
    """Integrate the yaw model over ``dt_s`` (semi-implicit Euler, stable at 0.02 s)."""
    r = math.radians(state.rate_deg_s)
    drag = params.damping_linear_nm_s * r + params.damping_quadratic_nm_s2 * abs(r) * r
    r += (torque_nm - drag) / params.inertia_kg_m2 * dt_s
    rate = math.degrees(r)
    return YawState((state.heading_deg + rate * dt_s) % 360.0, rate)


def body_frame_lowpass_critical_tau_s(gains: PdGains = PdGains(), params: YawParams = YawParams()) -> float:
    """Low-pass time constant (s) above which a heading loop on a DVL-local command filtered in
    the beam frame goes unstable (paper fig. 2); ``inf`` when it is stable for every one.

    With the ranges low-passed per beam, the command is heading + LP(uphill - heading), so the
    PD sees the lagged error x: tau x' = (uphill - heading) - x. Linearised (quadratic drag and
    the torque limit dropped), (I s^2 + D s)(tau s + 1) + Kp = 0 with D = d1 + Kd; Routh-Hurwitz
    gives stability iff D (I + D tau) > I Kp tau, i.e. tau < I D / (I Kp - D^2) when
    D^2 < I Kp (a loop damped less than zeta = 0.5). A world-frame low-pass of the normal does
    not depend on heading and adds no such loop.
    """
    per_rad = 180.0 / math.pi
    kp = gains.kp_nm_per_deg * per_rad
    d = params.damping_linear_nm_s + gains.kd_nm_per_deg_s * per_rad
    i = params.inertia_kg_m2
    margin = i * kp - d * d
    return math.inf if margin <= 0 else i * d / margin
