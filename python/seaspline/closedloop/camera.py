"""Survey camera: pose, rendering (in the core), image-offset tracking by phase correlation
(scikit-image), the capture trigger of paper sec. 4.1 (a new reference image once the view
has moved far enough), and per-image quality (incidence, perspective distortion)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from seaspline._core import HeightGrid
from seaspline.frames import camera_axis

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class CameraConfig:
    """Pinhole camera on a tilt unit (image size in pixels, horizontal field of view)."""

    width: int = 160
    height: int = 120
    hfov_deg: float = 60.0
    #: Capture when the tracked offset from the reference exceeds this fraction of the image height.
    capture_fraction: float = 0.5
    seed: int = 0


def camera_rotation(heading_deg: float, tilt_deg: float) -> F64:
    """Camera-to-world rotation (columns: image right, image down, optical axis; ENU) for a
    camera facing compass ``heading_deg`` and depressed ``tilt_deg`` below horizontal."""
    h = math.radians(heading_deg)
    fwd = camera_axis(heading_deg, tilt_deg)
    right = np.array([math.cos(h), -math.sin(h), 0.0])
    down = np.cross(fwd, right)
    return np.column_stack([right, down, fwd])


def tilt_for_heading_deg(normal: ArrayLike, heading_deg: float) -> float:
    """Camera depression below horizontal (deg) that brings the axis of a camera facing
    compass ``heading_deg`` closest to -``normal`` (ENU, upward unit normal).

    The axis (sin h cos t, cos h cos t, -sin t) meets -n at the angle whose cosine is
    A cos t + B sin t with A = -(n_e sin h + n_n cos h), B = n_z, largest at t = atan2(B, A):
    90 deg - slope when facing uphill, steeper when the heading is off. In (0, 180) deg.
    """
    n = np.asarray(normal, dtype=float)
    h = math.radians(heading_deg)
    along = -(n[0] * math.sin(h) + n[1] * math.cos(h))
    return math.degrees(math.atan2(float(n[2]), along))


def image_offset_px(reference: NDArray[np.float32], image: NDArray[np.float32]) -> tuple[float, float]:
    """Shift (rows, cols) that registers ``image`` onto ``reference`` (phase correlation,
    0.25 px resolution); NaN pixels (rays that missed) are filled with the image mean."""
    from skimage.registration import phase_cross_correlation

    def fill(a: NDArray[np.float32]) -> NDArray[np.float64]:
        b = np.asarray(a, dtype=float)
        return np.where(np.isfinite(b), b, np.nanmean(b) if np.isfinite(b).any() else 0.0)

    shift, _, _ = phase_cross_correlation(  # type: ignore[no-untyped-call]
        fill(reference), fill(image), upsample_factor=4, normalization=None
    )
    return float(shift[0]), float(shift[1])


@dataclass
class Capture:
    """A stored reference image and its metadata."""

    t_s: float
    position_m: tuple[float, float, float]
    heading_deg: float
    tilt_deg: float
    footprint_m: F64  # (4, 3) world corners: top-left, top-right, bottom-right, bottom-left
    incidence_deg: float
    distortion: float
    image: NDArray[np.float32]


def footprint_quality(grid: HeightGrid, footprint: F64, axis: F64) -> tuple[float, float]:
    """(incidence deg between the camera axis and the true terrain normal over the footprint,
    far/near edge length ratio). The normal is the least-squares plane through 5 x 5 terrain
    samples spread over the footprint."""
    if not np.isfinite(footprint).all():
        return float("nan"), float("nan")
    s = np.linspace(0, 1, 5)
    a, b = np.meshgrid(s, s)
    tl, tr, br, bl = footprint
    top = tl[None, None, :2] + a[..., None] * (tr - tl)[None, None, :2]
    bot = bl[None, None, :2] + a[..., None] * (br - bl)[None, None, :2]
    xy = (top + b[..., None] * (bot - top)).reshape(-1, 2)
    z = grid.height(xy)
    ok = np.isfinite(z)
    if ok.sum() < 3:
        return float("nan"), float("nan")
    design = np.column_stack([xy[ok], np.ones(ok.sum())])
    (gx, gy, _), *_ = np.linalg.lstsq(design, z[ok], rcond=None)
    n = np.array([-gx, -gy, 1.0]) / math.sqrt(gx * gx + gy * gy + 1.0)
    inc = math.degrees(math.acos(min(1.0, abs(float(np.dot(axis, -n))))))
    far = float(np.linalg.norm(tr - tl))
    near = float(np.linalg.norm(br - bl))
    return inc, far / near if near > 0 else float("nan")


class CaptureTrigger:
    """Tracks the image offset from the reference image; when it exceeds the threshold the
    frame becomes the new reference and is captured (the first frame is always captured).

    The offset is accumulated frame to frame: phase correlation of two frames is reliable
    while they overlap mostly, whereas a direct reference-to-frame correlation aliases once
    the shift nears half the image."""

    def __init__(self, cfg: CameraConfig) -> None:
        self.cfg = cfg
        self.previous: NDArray[np.float32] | None = None
        self.offset_px = np.zeros(2)
        self.threshold_px = cfg.capture_fraction * cfg.height

    def offer(self, image: NDArray[np.float32]) -> bool:
        """True when ``image`` should be captured (it then becomes the reference)."""
        if self.previous is None:
            self.previous = image
            return True
        self.offset_px += image_offset_px(self.previous, image)
        self.previous = image
        if math.hypot(*self.offset_px) > self.threshold_px:
            self.offset_px[:] = 0.0
            return True
        return False


def coverage_m2(footprints: list[F64], cell_m: float = 0.25) -> float:
    """Area (m^2) covered by the union of footprint quadrilaterals (rasterised)."""
    from matplotlib.path import Path as MplPath

    quads = [f[:, :2] for f in footprints if np.isfinite(f).all()]
    if not quads:
        return 0.0
    allp = np.vstack(quads)
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    xs = np.arange(lo[0], hi[0] + cell_m, cell_m)
    ys = np.arange(lo[1], hi[1] + cell_m, cell_m)
    gx, gy = np.meshgrid(xs, ys)
    pts = np.column_stack([gx.ravel(), gy.ravel()])
    covered = np.zeros(len(pts), dtype=bool)
    for q in quads:
        covered |= MplPath(q).contains_points(pts)
    return float(covered.sum() * cell_m * cell_m)
