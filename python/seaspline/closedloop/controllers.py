"""The heading-command sources of the closed-loop survey (``--controller``), one class each.

Every step a source sees what the vehicle knows (navigated position, beam directions from its
AHRS, DVL ranges, its own heading) and returns the heading command and its estimate of the
terrain normal, from which the camera tilt follows; ``None`` for the normal means the tilt
unit holds. Only the pilot (an oracle, not a peer) sees the true terrain.
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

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
from seaspline.io.dem import Dem, read_dem, write_dem
from seaspline.io.dive import Noise
from seaspline.io.sensors import RaySet
from seaspline.replay.config import SURVEY_RADIUS_M, RunConfig
from seaspline.replay.footprint import FootprintBlend
from seaspline.replay.predictors import plane_prediction
from seaspline.replay.step import PingInput, ReplayStep
from seaspline.replay.step_factory import build_live_step
from seaspline.settings import FilterSettings

F64 = NDArray[np.float64]
#: What each controller steers by.
CONTROLLERS: dict[str, str] = {
    "spline": "the live step (what seaspline live flies): map, survey-scale plane, footprint blend",
    "paper": "the paper's method alone: the spline map's normal at the vehicle's projection",
    "dvl": "the DVL-local plane of per-beam low-passed ranges (the paper's fig. 2 baseline; feeds back)",
    "dvl-world": "the DVL-local plane's normal low-passed in the world frame (does not feed back)",
    "pilot": "a pilot pointing uphill on the true terrain, with lag",
}


@dataclass
class Observation:
    """One step's inputs: the ping as the vehicle knows it (the step's own
    :class:`~seaspline.replay.step.PingInput`: time, the vehicle's navigated position, the
    DVL's (the navigated position plus the lever arm by the believed attitude), beam
    directions from the AHRS (k, 3), ranges (k,) m, the vehicle's heading), the previous
    command (deg), the true terrain gradient (d up / d east, d up / d north) for the pilot
    only, and the attitude the AHRS reports (heading, pitch, roll deg; what a vehicle would
    send), and the range sensors' pings since the last step (a multibeam's: one
    :class:`~seaspline.io.sensors.RaySet` each, in time order; the spline controller fuses
    them, the others steer by the DVL alone)."""

    ping: PingInput
    held_deg: float
    true_gradient: tuple[float, float]
    believed_attitude_deg: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    rays: tuple[RaySet, ...] = ()


class CommandSource(Protocol):
    def step(self, obs: Observation, dt_s: float) -> tuple[float, F64 | None]:
        """(heading command deg, terrain normal estimate (3,) or None)."""
        ...


class StepSource:
    """The step a vehicle in the water flies (``seaspline live``:
    :func:`~seaspline.replay.step_factory.build_live_step`) as the closed loop's ``spline``
    controller, so the survey flies what ``live`` flies: the input screen, the map from the
    a-priori ``dem``, the survey-scale plane and the footprint blend. The heading is the
    step's command; the camera's normal is the footprint blend's (what ``live`` tilts for),
    else the command's; the tilt unit holds where the step has no valid command.

    Parameters
    ----------
    run : RunConfig
        The step's settings (:func:`seaspline.closedloop.loop.survey_run_config`).
    noise : Noise
        The DVL's noise model, from which the filter's range sigma follows (as ``live``'s).
    dem : Dem
        The a-priori DEM; written to a private GeoTIFF the map reads its tiles from, as
        ``live --dem FILE`` does.
    max_records : int
        Pings of the step's records kept (the live loop's bound).
    """

    def __init__(self, run: RunConfig, noise: Noise, dem: Dem, *, max_records: int = 1000) -> None:
        self.run, self.noise, self.max_records = run, noise, max_records
        self._dir = tempfile.TemporaryDirectory(prefix="seaspline-survey-dem-")
        self.dem_file = Path(self._dir.name) / "dem.tif"
        write_dem(dem, self.dem_file)
        self.dem = read_dem(self.dem_file)
        #: The step (None until the first ping with a range).
        self.step_: ReplayStep | None = None

    def step(self, obs: Observation, dt_s: float) -> tuple[float, F64 | None]:
        ping = obs.ping
        if self.step_ is None:
            if not np.isfinite(ping.ranges_m).any():
                return obs.held_deg, None
            self.step_ = build_live_step(
                self.run,
                self.noise,
                ping.ranges_m,
                dem=self.dem,
                dem_file=self.dem_file,
                start_en=(float(ping.position_m[0]), float(ping.position_m[1])),
                first_heading_deg=ping.heading_deg,
                t0_s=ping.t_s,
                max_records=self.max_records,
            )
        # A range sensor's pings go in before the DVL's ping of the same step, as in the
        # replay (its command sees them).
        for rays in obs.rays:
            self.step_.add_rays(rays)
        cmd = self.step_.step(ping)
        if cmd is None or not cmd.valid:
            return obs.held_deg, None
        fp = self.step_.rec.footprint[-1]
        return cmd.heading_deg, np.asarray(fp.normal if fp is not None else cmd.normal, dtype=float)

    def sensors(self) -> dict[str, dict[str, Any]]:
        """Per range sensor, what its pings did (``metrics.json`` ``sensors``, as ``run``'s:
        :meth:`~seaspline.replay.rays.SensorTally.summary`); empty without one."""
        return {} if self.step_ is None else self.step_.sensor_summaries()


class PaperSource:
    """The paper's method alone (``--controller paper``): the spline Kalman filter's map,
    projected at the vehicle (the unbounded map or the dense filter over the prior's extent),
    with none of the live step's additions (no input screen, no survey-scale plane, no
    adaptive noise; docs/decisions/43-survey-flies-the-live-step.md).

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
        # The map and its command are the DVL's: it is where the beams start.
        ping = obs.ping
        dvl_pos, dirs, ranges = ping.dvl_position_m, ping.directions, ping.ranges_m
        k = len(ranges)
        map_pred_m = dvl_pred_m = np.full(k, np.nan)
        if self.blend is not None:
            # Both predictions of this ping's ranges before it is used (the blend's weights).
            origins = np.repeat(np.asarray(dvl_pos, dtype=float)[None, :], k, 0)
            hit = self._surface().intersect(origins, dirs, max_range_m=self.max_range_m)
            map_pred_m = np.asarray(hit.range_m, dtype=float)
            dvl_pred_m = plane_prediction(self._last_plane, dvl_pos, dirs)
        if self.started:
            self.f.predict(dt_s)
        self.started = True
        self.f.update(dvl_pos, dirs, ranges)
        cmd = self.f.command(dvl_pos, ping.heading_deg, self.min_slope_deg, self.footprint_radius_m, ping.t_s)
        dvl_normal: F64 | None = None
        if self.blend is not None:
            dvl = dvl_local_command(dvl_pos, dirs, ranges, self.min_slope_deg, obs.held_deg)
            if dvl.valid:
                ok = np.isfinite(ranges) & (ranges > 0)
                self._last_plane = fit_plane(dvl_pos + ranges[ok, None] * dirs[ok])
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
        measured = np.where(ranges > 0, ranges, np.nan)
        self.blend.update(
            ping.t_s, normal, cmd.heading_deg, dvl_normal, map_pred_m - measured, dvl_pred_m - measured
        )
        return cmd.heading_deg, self.blend.normal(normal)


class DvlBeamSource:
    """The paper's baseline: ranges low-passed per beam, plane with the current beams."""

    def __init__(self, tau_s: float, n_beams: int, min_slope_deg: float) -> None:
        self.lowpass, self.min_slope_deg = BeamRangeLowPass(tau_s, n_beams), min_slope_deg

    def step(self, obs: Observation, dt_s: float) -> tuple[float, F64 | None]:
        ping = obs.ping
        ranges = self.lowpass.update(ping.t_s, ping.ranges_m)
        c = dvl_local_command(ping.dvl_position_m, ping.directions, ranges, self.min_slope_deg, obs.held_deg)
        return (c.heading_deg, c.normal) if c.valid else (obs.held_deg, None)


class DvlWorldSource:
    """Each ping's DVL-local plane normal, low-passed in the world frame."""

    def __init__(self, tau_s: float, min_slope_deg: float) -> None:
        self.lowpass, self.min_slope_deg = NormalLowPass(tau_s), min_slope_deg

    def step(self, obs: Observation, dt_s: float) -> tuple[float, F64 | None]:
        ping = obs.ping
        c = dvl_local_command(
            ping.dvl_position_m, ping.directions, ping.ranges_m, self.min_slope_deg, obs.held_deg
        )
        if not c.valid:
            return obs.held_deg, None
        normal = self.lowpass.update(ping.t_s, c.normal)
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
    dem: Dem,
    run: RunConfig,
    *,
    noise: Noise,
    paper_settings: FilterSettings,
    start_en: tuple[float, float],
    tau_s: float,
    min_slope_deg: float,
    pilot_lag_s: float,
    start_heading_deg: float,
    n_beams: int = 4,
) -> CommandSource:
    """The command source named ``controller`` (a key of :data:`CONTROLLERS`). ``spline`` is the
    live step over the a-priori ``dem`` with the settings ``run`` and the DVL's ``noise``
    (:class:`StepSource`); ``paper`` the paper's map alone with ``paper_settings``, its prior
    the DEM fitted at ``run.cp_per_km``, ``run``'s map kind, window, survey-scale command
    radius and footprint blend, the window centred at ``start_en`` (:class:`PaperSource`); the
    DVL's low-pass has one state per beam of the ``n_beams``."""
    if controller == "spline":
        return StepSource(run, noise, dem)
    if controller == "paper":
        prior = SplineSurface.fit_dem(dem.east_m, dem.north_m, dem.up_m, run.cp_per_km)
        f: SplineTerrainFilter | SplineTerrainMap = (
            SplineTerrainFilter(prior, paper_settings)
            if run.map == "dense"
            else unbounded_map(prior, paper_settings, start_en, run.window_cp)
        )
        blend = (
            FootprintBlend(run.footprint_tau_s, run.footprint_error_tau_s) if run.footprint_blend else None
        )
        return PaperSource(f, min_slope_deg, SURVEY_RADIUS_M, blend, paper_settings.max_range_m)
    if controller == "dvl":
        return DvlBeamSource(tau_s, n_beams, min_slope_deg)
    if controller == "dvl-world":
        return DvlWorldSource(tau_s, min_slope_deg)
    if controller == "pilot":
        return PilotSource(start_heading_deg, pilot_lag_s, min_slope_deg)
    raise SettingsError(f"unknown controller {controller!r}; expected one of {', '.join(CONTROLLERS)}")
