"""Beam-frame low-pass of DVL ranges (the paper's temporally filtered DVL-local baseline)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import seaspline
from seaspline.closedloop.dvl_local import BeamRangeLowPass
from seaspline.errors import OutOfOrderTimeError


def test_first_order_response_and_dropout_hold() -> None:
    lp = BeamRangeLowPass(tau_s=2.0, n_beams=2)
    np.testing.assert_array_equal(lp.update(0.0, [1.0, np.nan]), [1.0, np.nan])
    # A step to 3 m on beam 0; beam 1 starts at its first lock.
    out = lp.update(1.0, [3.0, 5.0])
    assert out[0] == pytest.approx(1.0 + 2.0 * (1.0 - math.exp(-0.5)))
    assert out[1] == 5.0
    held = lp.update(2.0, [np.nan, np.nan])  # no lock: both hold
    np.testing.assert_array_equal(held, out)
    # Many time constants later the step has been reached.
    assert lp.update(40.0, [3.0, 5.0])[0] == pytest.approx(3.0, abs=1e-6)


def test_bad_input_is_refused() -> None:
    lp = BeamRangeLowPass(tau_s=1.0, n_beams=4)
    lp.update(5.0, [1.0, 1.0, 1.0, 1.0])
    with pytest.raises(OutOfOrderTimeError, match="before the previous"):
        lp.update(4.0, [1.0, 1.0, 1.0, 1.0])
    with pytest.raises(seaspline.InvalidInputError, match="t_s must be finite"):
        lp.update(float("nan"), [1.0, 1.0, 1.0, 1.0])
    with pytest.raises(seaspline.InvalidInputError, match="expected 4 ranges"):
        lp.update(6.0, [1.0, 1.0])
    with pytest.raises(seaspline.InvalidInputError, match="tau_s must be positive"):
        BeamRangeLowPass(tau_s=0.0, n_beams=4)
