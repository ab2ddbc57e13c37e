"""Frames and units: the one module that owns every attitude and beam conversion.

World: ENU metres (east, north, up). Vehicle attitude as navigation sensors report it:
``heading_deg`` (compass, 0 = north, clockwise), ``pitch_deg`` (bow up positive),
``roll_deg`` (starboard down positive), Tait-Bryan Z-Y-X; body frame forward-starboard-down.
DVL beam: ``azimuth_deg`` clockwise from body forward seen from above, ``tilt_deg`` from body
down. Angles are degrees at this boundary and radians inside the core.
"""

from __future__ import annotations

import math
from typing import Any, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]

#: NED -> ENU axis swap (also ENU -> NED: it is its own inverse).
NED_TO_ENU: F64 = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def beam_vectors_body(azimuth_deg: ArrayLike, tilt_deg: ArrayLike) -> F64:
    """Unit beam vectors (k, 3) in the body frame (forward, starboard, down)."""
    az = np.radians(np.asarray(azimuth_deg, dtype=float))
    tilt = np.radians(np.asarray(tilt_deg, dtype=float))
    return np.stack([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)], axis=-1)


def body_to_world(heading_deg: ArrayLike, pitch_deg: ArrayLike, roll_deg: ArrayLike) -> F64:
    """Rotation matrices (n, 3, 3) taking body (forward, starboard, down) vectors to ENU."""
    h = np.radians(np.atleast_1d(np.asarray(heading_deg, dtype=float)))
    p = np.radians(np.atleast_1d(np.asarray(pitch_deg, dtype=float)))
    r = np.radians(np.atleast_1d(np.asarray(roll_deg, dtype=float)))
    ch, sh, cp, sp, cr, sr = np.cos(h), np.sin(h), np.cos(p), np.sin(p), np.cos(r), np.sin(r)
    # R_ned_body = Rz(h) Ry(p) Rx(r).
    rot = np.empty((len(h), 3, 3))
    rot[:, 0, 0] = ch * cp
    rot[:, 0, 1] = ch * sp * sr - sh * cr
    rot[:, 0, 2] = ch * sp * cr + sh * sr
    rot[:, 1, 0] = sh * cp
    rot[:, 1, 1] = sh * sp * sr + ch * cr
    rot[:, 1, 2] = sh * sp * cr - ch * sr
    rot[:, 2, 0] = -sp
    rot[:, 2, 1] = cp * sr
    rot[:, 2, 2] = cp * cr
    return np.asarray(np.einsum("ij,njk->nik", NED_TO_ENU, rot))


def beam_directions_world(
    heading_deg: ArrayLike, pitch_deg: ArrayLike, roll_deg: ArrayLike, beams_body: F64
) -> F64:
    """World-frame unit beam directions (n, k, 3) for n attitudes and k body beams (k, 3)."""
    rot = body_to_world(heading_deg, pitch_deg, roll_deg)
    return np.asarray(np.einsum("nij,kj->nki", rot, beams_body))


def lever_arm_world(
    heading_deg: ArrayLike, pitch_deg: ArrayLike, roll_deg: ArrayLike, offset_body_m: ArrayLike
) -> F64:
    """World-frame offsets (n, 3) of a body-frame lever arm [forward, starboard, down] (metres)."""
    rot = body_to_world(heading_deg, pitch_deg, roll_deg)
    return np.asarray(np.einsum("nij,j->ni", rot, np.asarray(offset_body_m, dtype=float)))


@overload
def wrap_deg(angle_deg: float) -> float: ...
@overload
def wrap_deg(angle_deg: NDArray[np.floating[Any]] | list[float]) -> F64: ...
def wrap_deg(angle_deg: float | NDArray[np.floating[Any]] | list[float]) -> float | F64:
    """Wrap to [-180, 180) degrees: a float for a scalar, an array for an array."""
    if isinstance(angle_deg, int | float):
        return (angle_deg + 180.0) % 360.0 - 180.0
    a = np.asarray(angle_deg, dtype=float)
    return np.asarray((a + 180.0) % 360.0 - 180.0)


def heading_from_vector(east: ArrayLike, north: ArrayLike) -> F64:
    """Compass bearing in [0, 360) degrees of a horizontal vector."""
    h = np.degrees(np.arctan2(np.asarray(east, float), np.asarray(north, float))) % 360.0
    # A bearing a hair below 0 wraps to 360 - 1e-14, which rounds to 360.0 itself.
    return np.asarray(np.where(h >= 360.0, 0.0, h))


def heading_from_normal(normal: ArrayLike) -> F64:
    """Compass heading (deg, [0, 360)) that faces uphill on terrain with upward unit normal
    ``normal`` (..., 3): the bearing of the camera axis -n's horizontal part. The Rust core's
    ``orientation_from_normal`` uses the same convention."""
    n = np.asarray(normal, dtype=float)
    return heading_from_vector(-n[..., 0], -n[..., 1])


@overload
def camera_axis(heading_deg: float, tilt_deg: float) -> F64: ...
@overload
def camera_axis(heading_deg: NDArray[np.floating[Any]], tilt_deg: NDArray[np.floating[Any]]) -> F64: ...
def camera_axis(
    heading_deg: float | NDArray[np.floating[Any]], tilt_deg: float | NDArray[np.floating[Any]]
) -> F64:
    """Unit camera axis ENU of a camera facing compass ``heading_deg`` and depressed
    ``tilt_deg`` below the horizontal: (3,) for scalars, (n, 3) for arrays (n,)."""
    if isinstance(heading_deg, int | float) and isinstance(tilt_deg, int | float):
        h, t = math.radians(heading_deg), math.radians(tilt_deg)
        return np.array([math.sin(h) * math.cos(t), math.cos(h) * math.cos(t), -math.sin(t)])
    hr, tr = np.radians(heading_deg), np.radians(tilt_deg)
    return np.column_stack([np.sin(hr) * np.cos(tr), np.cos(hr) * np.cos(tr), -np.sin(tr)])
