"""Spline surface evaluation and derivatives against scipy, finite differences and the
partition of unity."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.interpolate import NdBSpline
from tests.surfaces import random_clamped_knots

import seaspline


def random_surface(rng: np.random.Generator, degree: int) -> tuple[seaspline.SplineSurface, NdBSpline]:
    nu, nv = rng.integers(degree + 1, degree + 9, size=2)
    tu = random_clamped_knots(rng, int(nu), degree)
    tv = random_clamped_knots(rng, int(nv), degree)
    cp = rng.uniform(-50, 50, size=(nu, nv, 3))
    ours = seaspline.SplineSurface(tu, tv, cp, degree=degree)
    theirs = NdBSpline((tu, tv), cp, degree)
    return ours, theirs


@pytest.mark.parametrize("degree", [1, 2, 3, 4, 5])
def test_evaluation_and_all_derivatives_match_scipy(rng: np.random.Generator, degree: int) -> None:
    for _ in range(5):
        ours, theirs = random_surface(rng, degree)
        uv = rng.uniform(0, 1, size=(500, 2))
        uv[:5] = np.array([[0, 0], [1, 1], [0, 1], [1, 0], [0.5, 1]])
        s = ours.evaluate(uv)
        scale = np.abs(theirs(uv)).max()
        np.testing.assert_allclose(s, theirs(uv), rtol=0, atol=1e-10 * scale)
        got = ours.derivatives(uv)
        for out, nu in zip(got, [(0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2)], strict=True):
            want = theirs(uv, nu=nu)
            tol = 1e-10 * max(np.abs(want).max(), 1.0)
            np.testing.assert_allclose(out, want, rtol=0, atol=tol, err_msg=f"nu={nu}")


def test_derivatives_match_finite_differences(rng: np.random.Generator) -> None:
    ours, _ = random_surface(rng, 3)
    uv = rng.uniform(0.05, 0.95, size=(200, 2))
    h = 1e-6
    _, su, sv, suu, suv, svv = ours.derivatives(uv)
    e_u, e_v = np.array([h, 0.0]), np.array([0.0, h])
    fd_su = (ours.evaluate(uv + e_u) - ours.evaluate(uv - e_u)) / (2 * h)
    fd_sv = (ours.evaluate(uv + e_v) - ours.evaluate(uv - e_v)) / (2 * h)
    d_p, d_m = ours.derivatives(uv + e_u), ours.derivatives(uv - e_u)
    fd_suu = (d_p[1] - d_m[1]) / (2 * h)
    fd_suv = (d_p[2] - d_m[2]) / (2 * h)
    d_p, d_m = ours.derivatives(uv + e_v), ours.derivatives(uv - e_v)
    fd_svv = (d_p[2] - d_m[2]) / (2 * h)
    # Knots inside [uv - h, uv + h] break the second derivative's continuity: skip those rows.
    t_all = np.concatenate([ours.knots_u, ours.knots_v])
    near = np.min(np.abs(uv[:, :, None] - t_all[None, None, :]), axis=(1, 2)) < 2 * h
    for got, fd, tol in [
        (su, fd_su, 1e-4),
        (sv, fd_sv, 1e-4),
        (suu, fd_suu, 1e-2),
        (suv, fd_suv, 1e-2),
        (svv, fd_svv, 1e-2),
    ]:
        scale = np.abs(got).max()
        np.testing.assert_allclose(got[~near], fd[~near], rtol=0, atol=tol * scale / 1e2)


def test_normals_are_unit_upward_and_orthogonal_to_tangents(rng: np.random.Generator) -> None:
    ours, _ = random_surface(rng, 3)
    uv = rng.uniform(0, 1, size=(300, 2))
    n = ours.normals(uv)
    _, su, sv, *_ = ours.derivatives(uv)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    assert np.all(n[:, 2] >= 0)

    def unit(a: np.ndarray) -> np.ndarray:
        return np.asarray(a / np.linalg.norm(a, axis=1, keepdims=True))

    assert np.abs(np.sum(n * unit(su), axis=1)).max() < 1e-10
    assert np.abs(np.sum(n * unit(sv), axis=1)).max() < 1e-10


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    degree=st.integers(1, 5),
    shift=st.tuples(*[st.floats(-1e5, 1e5)] * 3),
)
def test_partition_of_unity_and_translation_invariance(
    seed: int, degree: int, shift: tuple[float, float, float]
) -> None:
    rng = np.random.default_rng(seed)
    ours, _ = random_surface(rng, degree)
    uv = rng.uniform(0, 1, size=(50, 2))
    # Constant control points give a constant surface (the basis sums to one).
    const = np.broadcast_to(np.array([1.0, -2.0, 3.0]), ours.control_points.shape)
    np.testing.assert_allclose(
        ours.with_control_points(const).evaluate(uv),
        np.broadcast_to([1.0, -2.0, 3.0], (50, 3)),
        atol=1e-12,
    )
    # Adding B to every control point moves the surface by B (the filter's bias relies on it).
    moved = ours.with_control_points(ours.control_points + np.array(shift))
    tol = 1e-9 * (1 + np.abs(shift).max())
    np.testing.assert_allclose(moved.evaluate(uv), ours.evaluate(uv) + np.array(shift), atol=tol)


def test_read_only_copies_and_repr(rng: np.random.Generator) -> None:
    ours, _ = random_surface(rng, 3)
    cp = ours.control_points
    cp[...] = 0.0
    assert np.abs(ours.control_points).max() > 0  # the surface did not change
    assert ours.shape == cp.shape[:2]
    assert "SplineSurface(degree=3" in repr(ours)


def test_fused_normals_match_separate_call(rng: np.random.Generator) -> None:
    ours, _ = random_surface(rng, 3)
    uv = rng.uniform(0, 1, size=(100, 2))
    *ders, n = ours.derivatives(uv, normals=True)
    np.testing.assert_array_equal(n, ours.normals(uv))
    for a, b in zip(ders, ours.derivatives(uv), strict=True):
        np.testing.assert_array_equal(a, b)
