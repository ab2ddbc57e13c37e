"""The prior's own commands: what the a-priori DEM alone says, with no filter and no DVL.

A Bayesian update of a good prior should not lose to it, so every replay with a DEM scores
these beside the spline, the DVL-local plane and the pilot (metrics.json
``truth.perpendicularity_deg``, ``truth.prior_gain_deg``; docs/decisions/15-prior-as-baseline.md):

- ``dem_plane_2m``, ``dem_plane_10m``: the normal of the least-squares plane through the DEM's
  cells within 2 m and 10 m (horizontally) of the *navigated* position, the footprint and the
  survey scales. A disc that holds fewer than 7 cells around a cell centre (2 m on a 5 m DEM)
  grows until it does (around a cell corner it then holds 4 or more), so the plane is
  determined wherever the DEM has cells.
- ``prior_spline``: the normal of the DEM fitted at the replay's own knot spacing (the map's
  first state) at the navigated position's vertical projection.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from seaspline.io.dem import Dem

F64 = NDArray[np.float64]

#: The prior's commands, as metrics.json names them.
PRIOR_NAMES = ("dem_plane_2m", "dem_plane_10m", "prior_spline")
#: Cells a plane fit needs at least (a 3 x 3 neighbourhood less its corners' share).
MIN_PLANE_CELLS = 7
#: Bytes one of the per-point work arrays may take (points x cells in the disc x 8 bytes; about
#: ten of them live at once): the points are solved in chunks that keep to it.
_WORK_BYTES = 16e6


def dem_plane_normals(dem: Dem, en_m: F64, radius_m: float) -> F64:
    """Upward unit normals (n, 3) of least-squares planes z = a + b e + c n through the DEM's
    valid cells whose centres lie within ``radius_m`` (m) of each point ``en_m`` (n, 2), m.

    The radius grows, per DEM, to the smallest that holds :data:`MIN_PLANE_CELLS` cells. Rows
    are NaN where fewer than 3 valid cells lie in the disc (off the DEM, or in a hole).
    """
    en = np.asarray(en_m, dtype=float).reshape(-1, 2)
    e_axis, n_axis = np.asarray(dem.east_m, float), np.asarray(dem.north_m, float)
    h_e, h_n = abs(float(e_axis[1] - e_axis[0])), abs(float(n_axis[1] - n_axis[0]))
    r = float(radius_m)
    ke, kn = int(np.ceil(r / h_e)) + 1, int(np.ceil(r / h_n)) + 1
    de, dn = np.meshgrid(np.arange(-ke, ke + 1), np.arange(-kn, kn + 1))
    while np.sum((de * h_e) ** 2 + (dn * h_n) ** 2 <= r * r) < MIN_PLANE_CELLS:
        r = r + 0.5 * min(h_e, h_n)
        ke, kn = int(np.ceil(r / h_e)) + 1, int(np.ceil(r / h_n)) + 1
        de, dn = np.meshgrid(np.arange(-ke, ke + 1), np.arange(-kn, kn + 1))
    de_flat, dn_flat = de.ravel(), dn.ravel()
    ny, nx = dem.up_m.shape
    out = np.full((len(en), 3), np.nan)
    chunk = max(1, int(_WORK_BYTES / (8 * len(de_flat))))
    for lo in range(0, len(en), chunk):
        ok_pt = np.all(np.isfinite(en[lo : lo + chunk]), axis=1)
        # NaN points are solved at the first cell and dropped (w = 0) with their results.
        p = np.where(ok_pt[:, None], en[lo : lo + chunk], [e_axis[0], n_axis[0]])
        # The nearest cell of each point, then the neighbourhood around it.
        i0 = np.rint((p[:, 0] - e_axis[0]) / (e_axis[1] - e_axis[0])).astype(int)
        j0 = np.rint((p[:, 1] - n_axis[0]) / (n_axis[1] - n_axis[0])).astype(int)
        ii, jj = i0[:, None] + de_flat[None, :], j0[:, None] + dn_flat[None, :]
        inside = (ii >= 0) & (ii < nx) & (jj >= 0) & (jj < ny)
        ic, jc = np.clip(ii, 0, nx - 1), np.clip(jj, 0, ny - 1)
        x = e_axis[ic] - p[:, :1]
        y = n_axis[jc] - p[:, 1:2]
        z = dem.up_m[jc, ic]
        w = (inside & np.isfinite(z) & (x * x + y * y <= r * r) & ok_pt[:, None]).astype(float)
        z = np.where(w > 0, z, 0.0)
        # Weighted normal equations of [1, x, y] per point, solved together.
        s1, sx, sy = w.sum(1), (w * x).sum(1), (w * y).sum(1)
        sxx, syy, sxy = (w * x * x).sum(1), (w * y * y).sum(1), (w * x * y).sum(1)
        a = np.stack(
            [np.stack([s1, sx, sy], -1), np.stack([sx, sxx, sxy], -1), np.stack([sy, sxy, syy], -1)], -2
        )
        b = np.stack([(w * z).sum(1), (w * x * z).sum(1), (w * y * z).sum(1)], -1)
        good = ok_pt & (s1 >= 3) & (np.abs(np.linalg.det(a)) > 1e-9 * np.maximum(s1, 1.0) ** 3)
        coef = np.full((len(p), 3), np.nan)
        if good.any():
            coef[good] = np.linalg.solve(a[good], b[good][..., None])[..., 0]
        nrm = np.column_stack([-coef[:, 1], -coef[:, 2], np.ones(len(p))])
        out[lo : lo + len(p)] = nrm / np.linalg.norm(nrm, axis=1, keepdims=True)
    return out


def prior_spline_normals(dem: Dem, cp_per_km: float, positions_enu_m: F64, smoothing: float = 1e-4) -> F64:
    """Upward unit normals (n, 3) of the DEM fitted at ``cp_per_km`` with ``smoothing`` (the
    map's prior, before any update) at each position's (n, 3), m, closest point; NaN off the
    DEM or where the projection did not converge."""
    from seaspline._core import SplineSurface

    surface = SplineSurface.fit_dem(dem.east_m, dem.north_m, dem.up_m, cp_per_km, smoothing=smoothing)
    pos = np.asarray(positions_enu_m, dtype=float).reshape(-1, 3)
    out = np.full((len(pos), 3), np.nan)
    ok = np.all(np.isfinite(pos), axis=1)
    e0, n0, e1, n1 = dem.extent_m
    ok &= (pos[:, 0] >= e0) & (pos[:, 0] <= e1) & (pos[:, 1] >= n0) & (pos[:, 1] <= n1)
    if ok.any():
        hits = surface.project(pos[ok])
        normal = np.asarray(hits.normal, dtype=float)
        normal = normal * np.sign(normal[:, 2:3])  # upward
        out[ok] = np.where(np.asarray(hits.converged)[:, None], normal, np.nan)
    return out


def prior_axes(dem: Dem, cp_per_km: float, positions_enu_m: F64, smoothing: float = 1e-4) -> dict[str, F64]:
    """The prior's camera axes (n, 3) (minus the normal), by name, at the navigated positions."""
    en = np.asarray(positions_enu_m, dtype=float)[:, :2]
    return {
        "dem_plane_2m": -dem_plane_normals(dem, en, 2.0),
        "dem_plane_10m": -dem_plane_normals(dem, en, 10.0),
        "prior_spline": -prior_spline_normals(dem, cp_per_km, positions_enu_m, smoothing),
    }


def prior_gain_deg(perpendicularity: dict[str, dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Per scale (``within_2m``, ``within_10m``) and prior command: the prior's median error
    minus the spline's, deg (positive: the posterior beats that prior)."""
    out: dict[str, dict[str, float]] = {}
    for scale, by_name in perpendicularity.items():
        if "spline" not in by_name:
            continue
        spline = by_name["spline"]["median"]
        gains = {k: float(v["median"] - spline) for k, v in by_name.items() if k in PRIOR_NAMES}
        if gains:
            out[scale] = gains
    return out
