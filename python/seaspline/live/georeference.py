"""The live loop's geo-referencing (docs/live.md): from a ping's pose and ranges to the step's
:class:`~seaspline.replay.step.PingInput` in the map's frame.

- Where the vehicle's local frame lies in the DEM (``--dem-origin``): known before the dive
  (the local frame itself, or E,N given), or the EKF origin (GPS_GLOBAL_ORIGIN) projected
  into the DEM's CRS once it arrives. ``--nav usbl`` navigates in the DEM's CRS already.
- The DVL as mounted: its beams' azimuths turned by ``--dvl-rotation`` (else by the rotation
  the DVL reports), its lever arm ``--dvl-offset`` from the navigated point.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from seaspline.errors import LiveConfigError
from seaspline.frames import beam_directions_world, beam_vectors_body, lever_arm_world
from seaspline.io.dem import Dem
from seaspline.io.dive import Beam
from seaspline.live.dvl_input import DvlInput, WaterLinkedInput
from seaspline.live.navigation import NavSource, Pose
from seaspline.live.vehicle import VehicleState
from seaspline.replay.step import PingInput

# The live loop's logger, as before these were split out of it (tests and log filters name it).
log = logging.getLogger("seaspline.live.loop")


def check_mounting(offset_body_m: tuple[float, float, float], rotation_deg: float | None) -> None:
    """:class:`LiveConfigError` for a lever arm or a rotation the DVL cannot be mounted with."""
    off = offset_body_m
    if len(off) != 3 or not all(map(math.isfinite, off)) or max(map(abs, off)) > 10.0:
        raise LiveConfigError(f"--dvl-offset {off}: expected forward,starboard,down in m, each within 10 m")
    if rotation_deg is not None and not math.isfinite(rotation_deg):
        raise LiveConfigError(f"--dvl-rotation {rotation_deg}: not finite")


def fixed_dem_offset(dem: Dem | None, dem_origin: str, nav: NavSource) -> tuple[float, float] | None:
    """The local frame's origin in the DEM's coordinates, when known before the dive
    (None: from the EKF origin, at the first ping)."""
    origin = dem_origin
    if nav == "usbl":
        return (0.0, 0.0)  # the fixes are projected into the DEM's CRS directly
    if dem is None or origin == "local" or (origin == "auto" and dem.crs is None):
        return (0.0, 0.0)
    if origin == "auto":
        if nav != "mavlink":
            raise LiveConfigError(
                "--dem-origin auto needs the vehicle's EKF origin (--nav mavlink); with --nav dvl "
                "give --dem-origin E,N (the local origin in the DEM's CRS) or local"
            )
        return None
    try:
        e, n = (float(x) for x in origin.split(","))
    except ValueError:
        raise LiveConfigError(f"--dem-origin {origin!r}: expected auto, local or E,N (metres)") from None
    if not (math.isfinite(e) and math.isfinite(n)):
        raise LiveConfigError(f"--dem-origin {origin!r}: not finite")
    return (e, n)


def origin_offset(dem: Dem | None, vehicle: VehicleState) -> tuple[float, float] | None:
    """The EKF origin (GPS_GLOBAL_ORIGIN) projected into the DEM's CRS, once received."""
    v = vehicle
    if dem is None or not math.isfinite(v.origin_latitude_deg):
        return None
    from pyproj import Transformer

    tr = Transformer.from_crs("EPSG:4326", dem.crs, always_xy=True)
    e, n = tr.transform(v.origin_longitude_deg, v.origin_latitude_deg)
    log.info(
        "EKF origin %.7f, %.7f is %.2f E, %.2f N in %s",
        v.origin_latitude_deg,
        v.origin_longitude_deg,
        e,
        n,
        dem.crs,
    )
    return (float(e), float(n))


class Georeference:
    """The DEM offset and the DVL's mounting of one live run; see the module docstring."""

    def __init__(
        self,
        dem: Dem | None,
        *,
        dem_origin: str,
        nav: NavSource,
        dvl_offset_body_m: tuple[float, float, float],
        dvl_rotation_deg: float | None,
    ) -> None:
        self.dem = dem
        self.dvl_offset_body_m = dvl_offset_body_m
        self.dvl_rotation_deg = dvl_rotation_deg
        #: The local frame's origin in the DEM's coordinates (None: not known yet).
        self.offset_en = fixed_dem_offset(dem, dem_origin, nav)
        #: The DVL's beams as mounted and their unit vectors in the body frame (at the first ping).
        self.beams: tuple[Beam, ...] = ()
        self.body: np.ndarray | None = None
        #: The DVL's rotation applied to its beams, degrees, and where it came from (set at the
        #: first ping).
        self.mounting_rotation_deg = 0.0
        self.mounting_source = "none"

    def mount(self, dvl: DvlInput, beams: tuple[Beam, ...]) -> np.ndarray:
        """The DVL's beams as mounted (:attr:`beams`), as body-frame unit vectors (:attr:`body`)."""
        self.beams = self._mounted_beams(dvl, beams)
        self.body = beam_vectors_body([b.azimuth_deg for b in self.beams], [b.tilt_deg for b in self.beams])
        return self.body

    def _mounted_beams(self, dvl: DvlInput, beams: tuple[Beam, ...]) -> tuple[Beam, ...]:
        """The DVL's beams as mounted: azimuths turned by the configured rotation, else by the
        one the DVL reports (``get_config``), else not at all."""
        rotation = self.dvl_rotation_deg
        source = "--dvl-rotation"
        if rotation is None:
            rotation, source = dvl.mounting_rotation_deg, "the DVL's mounting_rotation_offset"
        if rotation is None:
            if isinstance(dvl, WaterLinkedInput):
                log.warning(
                    "no mounting_rotation_offset from the DVL (no get_config reply before the first "
                    "ping): its beams are taken as mounted X forward; give --dvl-rotation DEG if not"
                )
            return beams
        if rotation:
            log.info("DVL beams turned %.1f deg clockwise (%s)", rotation, source)
        self.mounting_rotation_deg, self.mounting_source = rotation, source
        return tuple(Beam((b.azimuth_deg + rotation) % 360.0, b.tilt_deg) for b in beams)

    def locate_origin(self, vehicle: VehicleState) -> bool:
        """Whether the DEM offset is known, projecting the EKF origin when it has arrived (the
        caller holds the lock ``vehicle`` is updated under)."""
        if self.offset_en is None:
            self.offset_en = origin_offset(self.dem, vehicle)
        return self.offset_en is not None

    def recorded_crs(self) -> str | None:
        """The recording's CRS with the local navigation: the DEM's when the pings are placed in
        it (not at the local frame), else none."""
        return self.dem.crs if self.dem is not None and self.offset_en != (0.0, 0.0) else None

    def in_dem(self, pose: Pose) -> Pose:
        """``pose`` with its east and north moved by the DEM offset."""
        assert self.offset_en is not None
        return (pose[0] + self.offset_en[0], pose[1] + self.offset_en[1], *pose[2:])

    def ping_input(self, t_s: float, pose: Pose, ranges: np.ndarray, previous_altitude_m: float) -> PingInput:
        """The step's ping: at ``pose`` (in the DEM, :meth:`in_dem`), the DVL's position by its
        lever arm and its beams in the world frame."""
        assert self.body is not None
        east, north, up, heading, pitch, roll = pose
        position = np.array([east, north, up])
        h, p, r = np.array([heading]), np.array([pitch]), np.array([roll])
        return PingInput(
            t_s=t_s,
            position_m=position,
            dvl_position_m=position + lever_arm_world(h, p, r, self.dvl_offset_body_m)[0],
            directions=beam_directions_world(h, p, r, self.body)[0],
            ranges_m=ranges,
            heading_deg=heading,
            previous_altitude_m=previous_altitude_m,
        )
