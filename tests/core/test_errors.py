"""Bad input raises a SeasplineError subclass whose message names the argument and value."""

from __future__ import annotations

import numpy as np
import pytest

import seaspline

T = seaspline.clamped_uniform_knots(5, 3)
CP = np.zeros((5, 5, 3))


def surface() -> seaspline.SplineSurface:
    cp = CP.copy()
    cp[:, :, 0] = np.linspace(0, 1, 5)[:, None]
    cp[:, :, 1] = np.linspace(0, 1, 5)[None, :]
    return seaspline.SplineSurface(T, T, cp)


def test_all_errors_share_the_base_class() -> None:
    for exc in (
        seaspline.InvalidInputError,
        seaspline.KnotVectorError,
        seaspline.DomainError,
        seaspline.FitError,
    ):
        assert issubclass(exc, seaspline.SeasplineError)


def test_wrong_control_point_shape() -> None:
    with pytest.raises(
        seaspline.InvalidInputError,
        match=r"control_points: expected shape \(nu, nv, 3\) = \(5, 5, 3\)",
    ):
        seaspline.SplineSurface(T, T, np.zeros((5, 4, 3)))


def test_wrong_dtype() -> None:
    with pytest.raises(seaspline.InvalidInputError, match="knots_u: expected an array of numbers, got str"):
        seaspline.SplineSurface("abc", T, CP)


def test_nan_control_point() -> None:
    cp = CP.copy()
    cp[2, 3, 1] = np.nan
    with pytest.raises(seaspline.InvalidInputError, match=r"control point \(2, 3\) has a non-finite"):
        seaspline.SplineSurface(T, T, cp)


def test_decreasing_knots() -> None:
    t = T.copy()
    t[5] = 0.1
    t[4] = 0.6
    with pytest.raises(
        seaspline.KnotVectorError, match=r"knots_u: knots must be non-decreasing: knot 5 = 0\.1"
    ):
        seaspline.SplineSurface(t, T, CP)


def test_too_few_control_points_and_bad_degree() -> None:
    with pytest.raises(seaspline.KnotVectorError, match="at least degree \\+ 1 = 4"):
        seaspline.clamped_uniform_knots(3, 3)
    with pytest.raises(seaspline.KnotVectorError, match=r"degree must be in 1\.\.=5, got 7"):
        seaspline.SplineSurface(T, T, CP, degree=7)


def test_uv_outside_domain_and_nan() -> None:
    s = surface()
    with pytest.raises(seaspline.DomainError, match=r"uv: v = 1.5 is outside the surface domain \[0, 1\]"):
        s.evaluate(np.array([[0.5, 1.5]]))
    with pytest.raises(seaspline.InvalidInputError, match="uv: query 0 has a non-finite coordinate"):
        s.normals(np.array([[np.nan, 0.5]]))
    with pytest.raises(seaspline.InvalidInputError, match=r"uv: expected shape \(n, 2\), got \[4, 3\]"):
        s.evaluate(np.zeros((4, 3)))


def test_nan_points_for_projection_and_rays() -> None:
    s = surface()
    with pytest.raises(seaspline.InvalidInputError, match="points: row 1 has a non-finite value"):
        s.project(np.array([[0.1, 0.2, 0.3], [np.inf, 0, 0]]))
    with pytest.raises(seaspline.InvalidInputError, match="directions: row 0 is the zero vector"):
        s.intersect(np.array([[0.5, 0.5, 1.0]]), np.zeros((1, 3)))


def test_fit_errors() -> None:
    e = np.arange(10.0)
    with pytest.raises(seaspline.InvalidInputError, match=r"up_m: expected shape \(ny, nx\) = \(10, 10\)"):
        seaspline.SplineSurface.fit_dem(e, e, np.zeros((10, 9)), cp_per_km=100)
    with pytest.raises(seaspline.FitError, match="only 0 finite heights"):
        seaspline.SplineSurface.fit_dem(e, e, np.full((10, 10), np.nan), cp_per_km=100)
    bad = e.copy()
    bad[4] = 2.0
    with pytest.raises(
        seaspline.InvalidInputError,
        match="east_m must be finite and strictly monotonic; problem at index 4",
    ):
        seaspline.SplineSurface.fit_dem(bad, e, np.zeros((10, 10)), cp_per_km=100)
    with pytest.raises(seaspline.KnotVectorError, match="cp_per_km"):
        seaspline.SplineSurface.fit_dem(e, e, np.zeros((10, 10)), cp_per_km=-1)
