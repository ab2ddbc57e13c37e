"""The heading-command sources of the closed-loop survey (``--controller``), one class each.

Every step a source sees what the vehicle knows (navigated position, beam directions from its
AHRS, DVL ranges, its own heading) and returns the heading command and its estimate of the
terrain normal, from which the camera tilt follows; ``None`` for the normal means the tilt
unit holds. Only the pilot (an oracle, not a peer) sees the true terrain.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from seaspline._core import (
    NormalLowPass,
    SplineSurface,
    SplineTerrainFilter,
    SplineTerrainMap,
    dvl_local_command,
    fit_plane,
)
from seaspline.closedloop.dvl_local import BeamRangeLowPass
from seaspline.errors import SettingsError
from seaspline.frames import heading_from_normal, heading_from_vector, wrap_deg
from seaspline.replay.config import DEFAULT_WINDOW_CP
from seaspline.replay.footprint import FootprintBlend
from seaspline.replay.predictors import plane_prediction
from seaspline.settings import FilterSettings

F64 = NDArray[np.float64]
#: What each controller steers by.
CONTROLLERS: dict[str, str] = {
    "spline": "the spline map's normal at the vehicle's projection (the paper's method)",
    "dvl": "the DVL-local plane of per-beam low-passed ranges (the paper's fig. 2 baseline; feeds back)",
    "dvl-world": "the DVL-local plane's normal low-passed in the world frame (does not feed back)",
    "pilot": "a pilot pointing uphill on the true terrain, with lag",
}


@dataclass
class Observation:
    """One step's inputs: time (s), navigated DVL position (3,) ENU m, believed beam
    directions (k, 3), ranges (k,) m, vehicle heading (deg), the previous command (deg), the
    true terrain gradient (d up / d east, d up / d north) for the pilot only, and the
    attitude the AHRS reports (heading, pitch, roll deg; what a vehicle would send)."""

    t_s: float
    nav_m: F64
    directions: F64
    ranges_m: F64
    heading_deg: float
    held_deg: float
    true_gradient: tuple[float, float]
    believed_attitude_deg: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    #: The DVL's lever arm in the world frame by the believed attitude (3,) m: ``nav_m`` less
    #: it is the vehicle's navigated position (what a vehicle reports).
    lever_m: tuple[float, float, float] = (0.0, 0.0, 0.0)


class CommandSource(Protocol):
    def step(self, obs: Observation, dt_s: float) -> tuple[float, F64 | None]:
        """(heading command deg, terrain normal estimate (3,) or None)."""
        ...


class SplineSource:
    """The paper's method: the spline Kalman filter's map, projected at the vehicle (the
    unbounded map or the dense filter over the prior's extent).

    With a ``blend`` (:class:`~seaspline.replay.footprint.FootprintBlend`, the replay's
    footprint blend) the camera's normal is the map's blended toward the DVL-local plane's by
    the two's measured range prediction errors: each ping's ranges are predicted, before the
    ping is used, by the map (ray cast) and by the previous ping's plane. The heading stays
    the map's.
    """

    def __init__(
        self,
        f: SplineTerrainFilter | SplineTerrainMap,
        min_slope_deg: float,
        footprint_radius_m: float = 0.0,
        blend: FootprintBlend | None = None,
        max_range_m: float = 200.0,
    ) -> None:
        self.f, self.min_slope_deg, self.started = f, min_slope_deg, False
        self.footprint_radius_m, self.blend, self.max_range_m = footprint_radius_m, blend, max_range_m
        self._last_plane: tuple[F64, F64] | None = None

    def _surface(self) -> SplineSurface:
        return self.f.surface if isinstance(self.f, SplineTerrainFilter) else self.f.window_surface

    def step(self, obs: Observation, dt_s: float) -> tuple[float, F64 | None]:
        k = len(obs.ranges_m)
        map_pred_m = dvl_pred_m = np.full(k, np.nan)
        if self.blend is not None:
            # Both predictions of this ping's ranges before it is used (the blend's weights).
            origins = np.repeat(np.asarray(obs.nav_m, dtype=float)[None, :], k, 0)
            hit = self._surface().intersect(origins, obs.directions, max_range_m=self.max_range_m)
            map_pred_m = np.asarray(hit.range_m, dtype=float)
            dvl_pred_m = plane_prediction(self._last_plane, obs.nav_m, obs.directions)
        if self.started:
            self.f.predict(dt_s)
        self.started = True
        self.f.update(obs.nav_m, obs.directions, obs.ranges_m)
        cmd = self.f.command(obs.nav_m, obs.heading_deg, self.min_slope_deg, self.footprint_radius_m, obs.t_s)
        dvl_normal: F64 | None = None
        if self.blend is not None:
            dvl = dvl_local_command(obs.nav_m, obs.directions, obs.ranges_m, self.min_slope_deg, obs.held_deg)
            if dvl.valid:
                ok = np.isfinite(obs.ranges_m) & (obs.ranges_m > 0)
                self._last_plane = fit_plane(obs.nav_m + obs.ranges_m[ok, None] * obs.directions[ok])
                dvl_normal = np.asarray(dvl.normal, dtype=float)
        if not cmd.valid:
            return obs.held_deg, None
        normal = np.asarray(cmd.normal, dtype=float)
        if self.footprint_radius_m > 0.0:
            # The heading from the survey-scale plane, the camera's tilt from the map's normal
            # at the point below it (the camera sees metres, not the plane of ten).
            point = self._surface().normals(cmd.uv[None, :])[0]
            normal = point if np.isfinite(point).all() else normal
        if self.blend is None:
            return cmd.heading_deg, normal
        measured = np.where(obs.ranges_m > 0, obs.ranges_m, np.nan)
        self.blend.update(
            obs.t_s, normal, cmd.heading_deg, dvl_normal, map_pred_m - measured, dvl_pred_m - measured
        )
        return cmd.heading_deg, self.blend.normal(normal)


class DvlBeamSource:
    """The paper's baseline: ranges low-passed per beam, plane with the current beams."""

    def __init__(self, tau_s: float, n_beams: int, min_slope_deg: float) -> None:
        self.lowpass, self.min_slope_deg = BeamRangeLowPass(tau_s, n_beams), min_slope_deg

    def step(self, obs: Observation, dt_s: float) -> tuple[float, F64 | None]:
        ranges = self.lowpass.update(obs.t_s, obs.ranges_m)
        c = dvl_local_command(obs.nav_m, obs.directions, ranges, self.min_slope_deg, obs.held_deg)
        return (c.heading_deg, c.normal) if c.valid else (obs.held_deg, None)


class DvlWorldSource:
    """Each ping's DVL-local plane normal, low-passed in the world frame."""

    def __init__(self, tau_s: float, min_slope_deg: float) -> None:
        self.lowpass, self.min_slope_deg = NormalLowPass(tau_s), min_slope_deg

    def step(self, obs: Observation, dt_s: float) -> tuple[float, F64 | None]:
        c = dvl_local_command(obs.nav_m, obs.directions, obs.ranges_m, self.min_slope_deg, obs.held_deg)
        if not c.valid:
            return obs.held_deg, None
        normal = self.lowpass.update(obs.t_s, c.normal)
        slope_deg = math.degrees(math.acos(min(1.0, float(normal[2]))))
        if slope_deg < self.min_slope_deg:
            return obs.held_deg, normal
        return float(heading_from_normal(normal)), normal


class PilotSource:
    """A pilot turning uphill on the true terrain with a first-order lag (travel heading held
    on slopes below ``min_slope_deg``)."""

    def __init__(self, start_heading_deg: float, lag_s: float, min_slope_deg: float) -> None:
        self.heading_deg, self.lag_s, self.min_slope_deg = start_heading_deg, lag_s, min_slope_deg

    def step(self, obs: Observation, dt_s: float) -> tuple[float, F64 | None]:
        gx, gy = obs.true_gradient
        slope_deg = math.degrees(math.atan(math.hypot(gx, gy)))
        target = float(heading_from_vector(gx, gy)) if slope_deg > self.min_slope_deg else self.heading_deg
        self.heading_deg += (1 - math.exp(-dt_s / self.lag_s)) * wrap_deg(target - self.heading_deg)
        normal = np.array([-gx, -gy, 1.0]) / math.sqrt(1.0 + gx * gx + gy * gy)
        return self.heading_deg % 360.0, normal


def unbounded_map(
    prior: SplineSurface, settings: FilterSettings, start_en: tuple[float, float], window_cp: int
) -> SplineTerrainMap:
    """The unbounded map on the prior's control-point spacing, its tiles fitted from the prior
    surface (:class:`~seaspline.io.dem_prior.SurfacePrior`), the window centred at the start."""
    from seaspline.io.dem_prior import SurfacePrior
    from seaspline.replay.maps import lattice_origin

    (u0, u1), (v0, v1) = prior.domain
    nu = prior.shape[0]
    cp = prior.control_points
    # The prior's own knot spacing (its east extent over its spans), so both maps resolve alike.
    spacing = float(cp[-1, 0, 0] - cp[0, 0, 0]) / (nu - 3)
    origin = lattice_origin(*start_en, spacing)
    start_z = float(prior.evaluate(np.array([[0.5 * (u0 + u1), 0.5 * (v0 + v1)]]))[0, 2])
    return SplineTerrainMap(
        spacing,
        origin,
        window_cp,
        settings,
        prior=SurfacePrior(prior, spacing, origin),
        plane_point=[start_en[0], start_en[1], start_z],
        centre_en=start_en,
    )


def make_source(
    controller: str,
    prior: SplineSurface,
    filter_settings: FilterSettings,
    *,
    tau_s: float,
    min_slope_deg: float,
    pilot_lag_s: float,
    start_heading_deg: float,
    map_kind: str = "unbounded",
    start_en: tuple[float, float] = (0.0, 0.0),
    window_cp: int = DEFAULT_WINDOW_CP,
    footprint_radius_m: float = 0.0,
    blend: FootprintBlend | None = None,
    n_beams: int = 4,
) -> CommandSource:
    """The command source named ``controller`` (a key of :data:`CONTROLLERS`); the spline's
    command plane has ``footprint_radius_m`` (m, 0 = the normal at the point) and its camera
    normal the footprint ``blend`` (None: the map's alone); the DVL's low-pass has one state
    per beam of the ``n_beams``."""
    if controller == "spline":
        f: SplineTerrainFilter | SplineTerrainMap = (
            SplineTerrainFilter(prior, filter_settings)
            if map_kind == "dense"
            else unbounded_map(prior, filter_settings, start_en, window_cp)
        )
        return SplineSource(f, min_slope_deg, footprint_radius_m, blend, filter_settings.max_range_m)
    if controller == "dvl":
        return DvlBeamSource(tau_s, n_beams, min_slope_deg)
    if controller == "dvl-world":
        return DvlWorldSource(tau_s, min_slope_deg)
    if controller == "pilot":
        return PilotSource(start_heading_deg, pilot_lag_s, min_slope_deg)
    raise SettingsError(f"unknown controller {controller!r}; expected one of {', '.join(CONTROLLERS)}")
