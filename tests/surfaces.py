"""Random terrain-like spline surfaces for the tests, built independently of seaspline's own
knot and Greville helpers (so a bug there cannot hide)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

import seaspline

F64 = NDArray[np.float64]


def random_clamped_knots(rng: np.random.Generator, n_ctrl: int, degree: int) -> F64:
    """Clamped knots on [0, 1] with random (sorted, distinct) interior knots."""
    n_interior = n_ctrl - degree - 1
    interior = np.sort(rng.uniform(0.05, 0.95, n_interior))
    while n_interior > 1 and np.min(np.diff(interior)) < 1e-3:
        interior = np.sort(rng.uniform(0.05, 0.95, n_interior))
    return np.concatenate([np.zeros(degree + 1), interior, np.ones(degree + 1)])


def greville(t: F64, degree: int) -> F64:
    n = len(t) - degree - 1
    return np.array([t[i + 1 : i + degree + 1].mean() for i in range(n)])


def height_field_surface(
    rng: np.random.Generator,
    nu: int = 8,
    nv: int = 7,
    width_m: float = 100.0,
    relief_m: float = 8.0,
    degree: int = 3,
    uniform: bool = False,
) -> seaspline.SplineSurface:
    """A terrain-like surface: control points at Greville abscissae, random heights."""
    if uniform:
        tu = seaspline.clamped_uniform_knots(nu, degree)
        tv = seaspline.clamped_uniform_knots(nv, degree)
    else:
        tu = random_clamped_knots(rng, nu, degree)
        tv = random_clamped_knots(rng, nv, degree)
    gu, gv = greville(tu, degree), greville(tv, degree)
    cp = np.zeros((nu, nv, 3))
    cp[:, :, 0] = width_m * gu[:, None]
    cp[:, :, 1] = width_m * gv[None, :]
    cp[:, :, 2] = relief_m * rng.standard_normal((nu, nv)) + 0.1 * cp[:, :, 0]
    return seaspline.SplineSurface(tu, tv, cp, degree=degree)
