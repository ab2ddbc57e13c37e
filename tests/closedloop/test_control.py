"""The PD heading loop on the ROV yaw model."""

from __future__ import annotations

import numpy as np
import pytest

from seaspline.closedloop.control import HeadingPD, YawState, step_yaw
from seaspline.frames import wrap_deg


def run(command: float, start: float, seconds: float = 60.0, dt: float = 0.02) -> np.ndarray:
    pd = HeadingPD()
    s = YawState(start)
    out = []
    for _ in range(int(seconds / dt)):
        s = step_yaw(s, pd.torque(command, s), dt)
        out.append(s.heading_deg)
    return np.array(out)


@pytest.mark.parametrize("step", [10.0, 45.0, 90.0])
def test_step_response_settles_with_bounded_overshoot(step: float) -> None:
    h = run(step, 0.0)
    err = np.array([wrap_deg(step - x) for x in h])
    overshoot = max(0.0, -err.min()) / step
    settled = np.flatnonzero(np.abs(err) > 0.02 * step)
    t_settle = (settled[-1] + 1) * 0.02 if len(settled) else 0.0
    print(f"step {step}: overshoot {overshoot:.1%}, 2% settling {t_settle:.1f} s")
    assert overshoot <= 0.05  # documented bound: 5%
    assert t_settle < 40.0
    assert abs(err[-1]) < 0.01 * step


def test_wrap_across_north_turns_the_short_way() -> None:
    h = run(10.0, 350.0)
    # Never passes through the south: the short way is +20 deg through north.
    assert all(abs(wrap_deg(x - 0.0)) <= 25.0 for x in h)
    assert abs(wrap_deg(h[-1] - 10.0)) < 0.2
    h = run(350.0, 10.0)
    assert all(abs(wrap_deg(x)) <= 25.0 for x in h)


def test_torque_saturates_and_nan_holds() -> None:
    from seaspline.closedloop.control import PdGains

    stiff = HeadingPD(PdGains(kp_nm_per_deg=20.0))
    assert stiff.torque(90.0, YawState(0.0)) == stiff.params.max_torque_nm
    assert stiff.torque(-90.0, YawState(0.0)) == -stiff.params.max_torque_nm
    pd = HeadingPD()
    assert pd.torque(float("nan"), YawState(123.0)) == 0.0
