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


def world_hits_m(dvl_position_m: ArrayLike, ranges_m: ArrayLike, directions: ArrayLike) -> F64:
    """World-frame beam hits, metres: ``dvl_position_m`` (..., 3) plus each range (..., k) along
    its unit direction (..., k, 3); one ping (3,), (k,), (k, 3) -> (k, 3), or n pings -> (n, k, 3).
    A NaN range (a dropout) gives a NaN hit."""
    origin = np.asarray(dvl_position_m, dtype=float)
    return np.asarray(origin[..., None, :] + np.asarray(ranges_m, dtype=float)[..., None] * directions)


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


# --- ROS (REP-103 / REP-105) -------------------------------------------------------------
# ROS world frames (``map``, ``odom``) are ENU like seaspline's; ROS body frames
# (``base_link``) are FLU (x forward, y left, z up), seaspline's are forward-starboard-down
# (FRD). Orientations are unit quaternions (x, y, z, w) rotating body vectors into the world.

#: FLU <-> FRD body axis flip (its own inverse).
FLU_TO_FRD: F64 = np.diag([1.0, -1.0, -1.0])


def quaternion_to_matrix(q_xyzw: ArrayLike) -> F64:
    """Rotation matrices (n, 3, 3) of quaternions (n, 4) or (4,) ordered x, y, z, w (ROS order;
    normalised here, so a non-unit quaternion is accepted; an all-zero one gives NaN)."""
    q = np.atleast_2d(np.asarray(q_xyzw, dtype=float))
    with np.errstate(invalid="ignore", divide="ignore"):
        q = q / np.linalg.norm(q, axis=1, keepdims=True)
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    rot = np.empty((len(q), 3, 3))
    rot[:, 0, 0] = 1 - 2 * (y * y + z * z)
    rot[:, 0, 1] = 2 * (x * y - z * w)
    rot[:, 0, 2] = 2 * (x * z + y * w)
    rot[:, 1, 0] = 2 * (x * y + z * w)
    rot[:, 1, 1] = 1 - 2 * (x * x + z * z)
    rot[:, 1, 2] = 2 * (y * z - x * w)
    rot[:, 2, 0] = 2 * (x * z - y * w)
    rot[:, 2, 1] = 2 * (y * z + x * w)
    rot[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return rot


def matrix_to_quaternion(rot: ArrayLike) -> F64:
    """Unit quaternions (n, 4), x, y, z, w with w >= 0, of rotation matrices (n, 3, 3)."""
    r = np.asarray(rot, dtype=float).reshape(-1, 3, 3)
    out = np.empty((len(r), 4))
    for i, m in enumerate(r):
        # Shepperd's method: divide by the largest of the four candidate terms.
        tr = m[0, 0] + m[1, 1] + m[2, 2]
        k = int(np.argmax([tr, m[0, 0], m[1, 1], m[2, 2]]))
        if k == 0:
            s = 2.0 * math.sqrt(1.0 + tr)
            q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4]
        elif k == 1:
            s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
            q = [s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
        elif k == 2:
            s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
            q = [(m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
        else:
            s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
            q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4, (m[1, 0] - m[0, 1]) / s]
        out[i] = q if q[3] >= 0 else [-v for v in q]
    return out


def attitude_from_matrix(rot_enu_frd: ArrayLike) -> tuple[F64, F64, F64]:
    """Compass ``heading_deg`` [0, 360), ``pitch_deg`` (bow up +) and ``roll_deg`` (starboard
    down +), each (n,), of body (FRD) -> ENU rotations (n, 3, 3): the inverse of
    :func:`body_to_world`."""
    r = np.einsum("ij,njk->nik", NED_TO_ENU, np.asarray(rot_enu_frd, dtype=float).reshape(-1, 3, 3))
    heading = np.degrees(np.arctan2(r[:, 1, 0], r[:, 0, 0])) % 360.0
    pitch = np.degrees(np.arcsin(np.clip(-r[:, 2, 0], -1.0, 1.0)))
    roll = np.degrees(np.arctan2(r[:, 2, 1], r[:, 2, 2]))
    return np.asarray(np.where(heading >= 360.0, 0.0, heading)), pitch, roll


#: Fixed-point steps of :func:`mounted_attitude` (each removes the heading's error; four bring
#: it below 1e-9 deg at 30 deg tilts).
MOUNT_STEPS = 6


def azimuth_turn(angle_deg: float) -> F64:
    """The rotation (3, 3) in the body frame [forward, starboard, down] that turns a vector's
    azimuth clockwise (seen from above) by ``angle_deg``."""
    c, s = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def mounted_attitude(
    mount_yaw_deg: float, heading_deg: ArrayLike, pitch_deg: ArrayLike, roll_deg: ArrayLike
) -> tuple[F64, F64, F64]:
    """For an instrument mounted ``mount_yaw_deg`` clockwise on the vehicle that reports the
    vehicle's heading with its own pitch and roll (each (n,), deg): the instrument's own yaw
    and the vehicle's pitch and roll, (n,) each, deg. The yaw is heading + mount when level and,
    under tilt, the one whose vehicle (the instrument turned back by the mount) heads
    ``heading_deg`` (fixed-point steps). NaN in, NaN out."""
    h = np.asarray(heading_deg, dtype=float)
    p, r = np.asarray(pitch_deg, dtype=float), np.asarray(roll_deg, dtype=float)
    if mount_yaw_deg == 0.0:
        return h, p, r
    back = azimuth_turn(-mount_yaw_deg)
    yaw = h + mount_yaw_deg
    for _ in range(MOUNT_STEPS):
        vh, vp, vr = attitude_from_matrix(np.einsum("nij,jk->nik", body_to_world(yaw, p, r), back))
        yaw = yaw + ((h - vh + 180.0) % 360.0 - 180.0)
    return np.asarray(yaw), vp, vr


def attitude_from_ros_quaternion(q_xyzw: ArrayLike) -> tuple[F64, F64, F64]:
    """``heading_deg``, ``pitch_deg``, ``roll_deg`` (n,) (this module's conventions) of REP-103
    orientations (n, 4) x, y, z, w: FLU body in the ENU world. REP-103 yaw 0 faces east
    (heading 90); its positive pitch is bow down (pitch_deg negative)."""
    return attitude_from_matrix(np.einsum("nij,jk->nik", quaternion_to_matrix(q_xyzw), FLU_TO_FRD))


def ros_quaternion_from_attitude(heading_deg: ArrayLike, pitch_deg: ArrayLike, roll_deg: ArrayLike) -> F64:
    """REP-103 orientations (n, 4) x, y, z, w (FLU body in ENU) of compass attitudes (n,),
    degrees: the inverse of :func:`attitude_from_ros_quaternion`."""
    return matrix_to_quaternion(
        np.einsum("nij,jk->nik", body_to_world(heading_deg, pitch_deg, roll_deg), FLU_TO_FRD)
    )


def flu_to_frd(v_flu: ArrayLike) -> F64:
    """Body vectors (..., 3) from FLU (ROS ``base_link``) to FRD (this module's body frame);
    the same flip takes FRD back to FLU."""
    return np.asarray(np.asarray(v_flu, dtype=float) * np.array([1.0, -1.0, -1.0]))
