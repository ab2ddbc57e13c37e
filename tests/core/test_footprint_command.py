"""The command over the camera footprint (``footprint_radius_m``): on a planted knot-scale
ridge its normal is that of the plane fitted by brute force to the map over the footprint
disk (within 1.5 deg: 19 samples), while the point normal (the paper's) is 3 deg or more
off; on a plane both are the plane's."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray

from seaspline import InvalidInputError, SplineSurface, SplineTerrainFilter

F64 = NDArray[np.float64]


def _ridge_map() -> SplineSurface:
    # A ridge across east at north = 100 m (Gaussian, sigma 3 m, 4 m high) on a flat floor,
    # fitted at 200 cp/km: the crest is about one knot spacing wide.
    e = np.arange(0.0, 200.0, 1.0)
    n = np.arange(0.0, 200.0, 1.0)
    _, nn = np.meshgrid(e, n)
    z = -50.0 + 4.0 * np.exp(-0.5 * ((nn - 100.0) / 3.0) ** 2)
    return SplineSurface.fit_dem(e, n, z, 200.0)


def _plane_fit_normal(surface: SplineSurface, centre_en: F64, radius_m: float) -> F64:
    """Normal of the least-squares plane through the surface's points within ``radius_m``
    (horizontally) of ``centre_en``, from a dense parameter grid."""
    (u0, u1), (v0, v1) = surface.domain
    uu, vv = np.meshgrid(np.linspace(u0, u1, 800), np.linspace(v0, v1, 800))
    pts = surface.evaluate(np.column_stack([uu.ravel(), vv.ravel()]))
    near = np.hypot(pts[:, 0] - centre_en[0], pts[:, 1] - centre_en[1]) <= radius_m
    p = pts[near]
    a = np.column_stack([p[:, 0] - centre_en[0], p[:, 1] - centre_en[1], np.ones(len(p))])
    gx, gy, _ = np.linalg.lstsq(a, p[:, 2], rcond=None)[0]
    nrm = np.array([-gx, -gy, 1.0])
    return np.asarray(nrm / np.linalg.norm(nrm))


def _angle_deg(a: F64, b: F64) -> float:
    return float(np.degrees(np.arccos(np.clip(np.dot(a, b), -1.0, 1.0))))


@pytest.mark.parametrize("north_m", [96.0, 106.0])
def test_footprint_normal_follows_the_footprint_plane_on_a_ridge(north_m: float) -> None:
    surface = _ridge_map()
    f = SplineTerrainFilter(surface)
    above = np.array([100.0, north_m, -40.0])
    point = f.command(above, min_slope_deg=0.0)
    wide = f.command(above, min_slope_deg=0.0, footprint_radius_m=5.0)
    hit = surface.evaluate(np.asarray(point.uv)[None, :])[0]
    truth = _plane_fit_normal(surface, hit[:2], 5.0)
    assert _angle_deg(np.asarray(wide.normal), truth) < 1.5
    assert _angle_deg(np.asarray(point.normal), truth) > 3.0
    assert wide.valid and np.array_equal(wide.uv, point.uv)


def test_on_a_plane_the_footprint_and_point_normals_agree() -> None:
    e = np.arange(0.0, 200.0, 2.0)
    ee, nn = np.meshgrid(e, e)
    surface = SplineSurface.fit_dem(e, e, -50.0 + 0.1 * ee + 0.05 * nn, 50.0)
    f = SplineTerrainFilter(surface)
    a = f.command([100.0, 100.0, -30.0], footprint_radius_m=0.0)
    b = f.command([100.0, 100.0, -30.0], footprint_radius_m=8.0)
    assert _angle_deg(np.asarray(a.normal), np.asarray(b.normal)) < 1e-6
    with pytest.raises(InvalidInputError, match="footprint_radius_m"):
        f.command([100.0, 100.0, -30.0], footprint_radius_m=-1.0)
