"""The simulated DVL, one model for the dive simulator and the closed-loop survey: ray-cast
ranges along each beam plus noise (a constant and a range-proportional part), dropouts (no
bottom lock, NaN) and fish (a return short of the bottom)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from seaspline._core import HeightGrid

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class DvlModel:
    """Bottom-track range errors (one sigma) and failure rates per beam and ping."""

    range_sigma_m: float = 0.02
    range_sigma_frac: float = 0.005
    dropout_prob: float = 0.02
    outlier_prob: float = 0.005
    #: Fish return at this fraction range of the true range (uniform).
    outlier_fraction: tuple[float, float] = (0.3, 0.8)
    max_range_m: float = 60.0

    def measure(self, grid: HeightGrid, origins_m: F64, directions: F64, rng: np.random.Generator) -> F64:
        """Measured ranges (n, k), metres, NaN where a beam has no lock.

        Parameters
        ----------
        grid : the truth terrain.
        origins_m : (n, 3) transducer positions, ENU metres.
        directions : (n, k, 3) unit beam directions, ENU.
        """
        n, k, _ = directions.shape
        true_m = grid.ray_cast(
            np.repeat(origins_m, k, axis=0), directions.reshape(-1, 3), self.max_range_m
        ).reshape(n, k)
        sigma = self.range_sigma_m + self.range_sigma_frac * np.nan_to_num(true_m)
        ranges = true_m + sigma * rng.standard_normal((n, k))
        ranges[rng.uniform(size=(n, k)) < self.dropout_prob] = np.nan
        fish = rng.uniform(size=(n, k)) < self.outlier_prob
        ranges[fish] *= rng.uniform(*self.outlier_fraction, int(fish.sum()))
        return np.asarray(ranges)
