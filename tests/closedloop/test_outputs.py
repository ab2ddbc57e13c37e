"""The survey's figures say what they draw."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from seaspline.closedloop.outputs import heading_figure


def test_the_heading_figure_says_its_headings_are_unwrapped() -> None:
    # A vehicle turning through north twice (350 -> 70 deg, compass): unwrapped it reaches 430.
    t_s = np.linspace(0.0, 100.0, 201)
    heading_deg = (350.0 + 0.8 * t_s) % 360.0
    command_deg = (heading_deg + 5.0) % 360.0
    fig = heading_figure(t_s, heading_deg, command_deg, "spline")
    try:
        (ax,) = fig.axes
        lines = {str(line.get_label()): line for line in ax.get_lines()}
        shown = np.asarray(lines["vehicle heading"].get_ydata(), dtype=float)
        command = np.asarray(lines["commanded heading"].get_ydata(), dtype=float)
        # No jump through north, so it leaves [0, 360): the axis must say so.
        assert shown.max() > 360.0 and np.abs(np.diff(shown)).max() < 1.0
        np.testing.assert_allclose(command - shown, 5.0, atol=1e-9)
        assert "unwrapped" in ax.get_ylabel()
        # North is marked where the curves cross it.
        norths = [line for label, line in lines.items() if label.startswith("_")]
        assert [float(np.asarray(n.get_ydata())[0]) for n in norths] == [360.0]
    finally:
        plt.close(fig)
