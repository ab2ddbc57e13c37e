"""Type stubs for the Rust extension ``seaspline._core`` (crates/seaspline-py).

Checked against the compiled extension by ``tests/test_core_stub.py`` (``mypy.stubtest``):
a missing, extra or mistyped member fails the test suite.

Frames and units throughout: world ENU (east, north, up), metres; angles in degrees unless a
name says ``_rad``; ``n`` is a batch size, ``k`` a number of beams, ``N`` the filter's state
size ``3 * nu * nv + 3``.
"""

import math
import os
from collections.abc import Callable, Mapping
from typing import Any, Final, Literal, Self, TypeAlias, final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from seaspline.settings import FilterSettings

__all__ = [
    "BEAM_PROJECTION_FAILED",
    "BEAM_REJECTED",
    "BEAM_SKIPPED",
    "BEAM_USED",
    "FILTER_SETTINGS",
    "Command",
    "DomainError",
    "FilterError",
    "FitError",
    "HeightGrid",
    "IntersectionResult",
    "InvalidInputError",
    "KnotVectorError",
    "NormalLowPass",
    "Pd0Stream",
    "ProjectionResult",
    "SeasplineError",
    "SplineSurface",
    "SplineTerrainFilter",
    "SplineTerrainMap",
    "UpdateReport",
    "__version__",
    "clamped_uniform_knots",
    "command_from_normal",
    "dvl_local_command",
    "fit_lattice_heights",
    "fit_plane",
    "greville_abscissae",
    "n_ctrl_for_extent",
    "plane_spline",
    "read_pd0",
    "validate_filter_settings",
]

__version__: str

class SeasplineError(Exception):
    """Base class of every seaspline error."""

class InvalidInputError(SeasplineError):
    """An argument has the wrong shape, dtype or type, holds NaN/inf, or is out of range."""

class KnotVectorError(SeasplineError):
    """A knot vector or degree is invalid."""

class DomainError(SeasplineError):
    """A (u, v) parameter lies outside the surface domain."""

class FitError(SeasplineError):
    """A least-squares fit could not be computed."""

class FilterError(SeasplineError):
    """The Kalman filter was given an inconsistent state or input."""

#: ``UpdateReport.status`` codes: used, skipped (no lock / out of range), rejected by the
#: gate, projection failed.
BEAM_USED: Final[int]
BEAM_SKIPPED: Final[int]
BEAM_REJECTED: Final[int]
BEAM_PROJECTION_FAILED: Final[int]

_SettingType: TypeAlias = Literal["float", "optional_float", "int", "str"]
_SettingValue: TypeAlias = float | int | str | None

#: The filter settings, from the core's table: ``(name, type, unit, default, doc)`` per
#: setting in declaration order; ``default`` is the Python value (None for
#: ``vertical_sigma_m``: same as ``position_sigma_m``); ``doc`` ends with the valid range.
FILTER_SETTINGS: Final[tuple[tuple[str, _SettingType, str, _SettingValue, str], ...]]

def validate_filter_settings(settings: FilterSettings | Mapping[str, _SettingValue]) -> None:
    """Check filter settings as ``SplineTerrainFilter`` would, without building a filter.

    Raises
    ------
    InvalidInputError
        Naming the setting and its value (unknown name, wrong type, out of range).
    """

@final
class ProjectionResult:
    """Closest points of ``SplineSurface.project`` for ``n`` query points."""

    @property
    def uv(self) -> NDArray[np.float64]:
        """(n, 2) parameters of the closest points."""
    @property
    def point(self) -> NDArray[np.float64]:
        """(n, 3) closest surface points, m."""
    @property
    def normal(self) -> NDArray[np.float64]:
        """(n, 3) upward unit normals at the closest points."""
    @property
    def distance_m(self) -> NDArray[np.float64]:
        """(n,) point-to-surface distances, m."""
    @property
    def converged(self) -> NDArray[np.bool_]:
        """(n,) whether Newton converged."""
    @property
    def iterations(self) -> NDArray[np.uint32]:
        """(n,) Newton iterations used."""

@final
class IntersectionResult:
    """First ray hits of ``SplineSurface.intersect`` for ``n`` rays."""

    @property
    def range_m(self) -> NDArray[np.float64]:
        """(n,) range along the unit direction, m; NaN where the ray misses."""
    @property
    def uv(self) -> NDArray[np.float64]:
        """(n, 2) parameters of the hits (NaN on a miss)."""
    @property
    def point(self) -> NDArray[np.float64]:
        """(n, 3) hit points, m (NaN on a miss)."""

@final
class SplineSurface:
    """A tensor-product B-spline surface S(u, v) (paper eq. 1) in the world frame, m."""

    def __new__(
        cls, knots_u: ArrayLike, knots_v: ArrayLike, control_points: ArrayLike, degree: int = 3
    ) -> Self:
        """From knot vectors (nu + degree + 1,), (nv + degree + 1,) and control points (nu, nv, 3), m."""
    @property
    def degree(self) -> int:
        """Polynomial degree p."""
    @property
    def knots_u(self) -> NDArray[np.float64]:
        """Knot vector in u, (nu + p + 1,), a copy."""
    @property
    def knots_v(self) -> NDArray[np.float64]:
        """Knot vector in v, (nv + p + 1,), a copy."""
    @property
    def shape(self) -> tuple[int, int]:
        """(nu, nv): control points along u and v."""
    @property
    def control_points(self) -> NDArray[np.float64]:
        """Control points (nu, nv, 3), m, a copy."""
    @property
    def domain(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """Parameter domain ((u0, u1), (v0, v1))."""
    def evaluate(self, uv: ArrayLike) -> NDArray[np.float64]:
        """S(u, v) at uv (n, 2) -> (n, 3), m."""
    def derivatives(self, uv: ArrayLike, normals: bool = False) -> list[NDArray[np.float64]]:
        """[S, Su, Sv, Suu, Suv, Svv] at uv (n, 2), each (n, 3) (m per unit parameter^k);
        with ``normals=True`` also the upward unit normals (n, 3)."""
    def normals(self, uv: ArrayLike) -> NDArray[np.float64]:
        """Upward unit normals (paper eq. 14) at uv (n, 2) -> (n, 3); NaN where degenerate."""
    def project(
        self,
        points: ArrayLike,
        uv0: ArrayLike | None = None,
        max_iter: int = 40,
        cold_fallback: bool = True,
    ) -> ProjectionResult:
        """Closest points to ``points`` (n, 3), m (paper eqs. 10-14).

        ``uv0`` (n, 2) warm-starts each point (retried cold if it does not converge, unless
        ``cold_fallback=False``); without it every point starts from a candidate grid.
        """
    def intersect(
        self,
        origins: ArrayLike,
        directions: ArrayLike,
        max_range_m: float = 1.0e4,
        uv0: ArrayLike | None = None,
    ) -> IntersectionResult:
        """First hits of rays ``origins`` (n, 3) + t ``directions`` (n, 3), 0 <= t <= ``max_range_m`` (m)."""
    @staticmethod
    def fit_dem(
        east_m: ArrayLike,
        north_m: ArrayLike,
        up_m: ArrayLike,
        cp_per_km: float,
        degree: int = 3,
        site_box: ArrayLike | None = None,
        smoothing: float = ...,
    ) -> SplineSurface:
        """Least-squares height-field fit of a DEM grid (paper sec. 4.2).

        ``east_m`` (nx,), ``north_m`` (ny,) monotonic, m; ``up_m`` (ny, nx), m, NaN = no data;
        ``cp_per_km`` control points per km; ``site_box`` [e0, n0, e1, n1], m (default: the
        grid's extent); ``smoothing`` >= 0, dimensionless (default 1e-4).
        """
    @staticmethod
    def fit_points(
        x_m: ArrayLike,
        y_m: ArrayLike,
        z_m: ArrayLike,
        site_box: ArrayLike,
        cp_per_km: float,
        degree: int = 3,
        smoothing: float = ...,
    ) -> SplineSurface:
        """Least-squares height-field fit of scattered points ``x_m``, ``y_m``, ``z_m`` (n,), m,
        over ``site_box`` [e0, n0, e1, n1], m; ``smoothing`` as in ``fit_dem`` (default 1e-4)."""
    def with_control_points(self, control_points: ArrayLike) -> SplineSurface:
        """A copy with new control points (nu, nv, 3), m, and the same knots."""

def clamped_uniform_knots(n_ctrl: int, degree: int = 3) -> NDArray[np.float64]:
    """Clamped uniform knot vector on [0, 1], (n_ctrl + degree + 1,)."""

def greville_abscissae(t: ArrayLike, degree: int = 3) -> NDArray[np.float64]:
    """Greville abscissae of knot vector ``t``, (n_ctrl,)."""

def n_ctrl_for_extent(extent_m: float, cp_per_km: float, degree: int = 3) -> int:
    """Control points along an axis of ``extent_m`` (m) at ``cp_per_km`` (at least degree + 1)."""

@final
class Command:
    """A camera orientation command at one sample (degrees, world ENU)."""

    @property
    def heading_deg(self) -> float:
        """Compass bearing of the camera axis' horizontal part (faces uphill), deg in [0, 360)."""
    @property
    def tilt_deg(self) -> float:
        """Depression of the camera axis below horizontal, deg (90 = straight down)."""
    @property
    def slope_deg(self) -> float:
        """Terrain slope, deg."""
    @property
    def normal(self) -> NDArray[np.float64]:
        """Upward unit normal (3,) (NaN when not valid)."""
    @property
    def uv(self) -> NDArray[np.float64]:
        """Surface parameters (2,) of the projected point (NaN for the DVL-local command)."""
    @property
    def valid(self) -> bool:
        """A command exists at this sample."""
    @property
    def heading_held(self) -> bool:
        """The heading is the held one: the slope is below ``min_slope_deg``, or the heading's
        sigma above the filter's ``max_heading_sigma_deg``."""
    @property
    def off_map(self) -> bool:
        """The vehicle is beside the map (its closest point is on the boundary)."""
    @property
    def folded(self) -> bool:
        """The map is folded under the vehicle (no command: it would be the underside's normal)."""
    @property
    def heading_sigma_deg(self) -> float:
        """One-sigma heading uncertainty, deg (NaN when unknown or held for the slope)."""
    @property
    def tilt_sigma_deg(self) -> float:
        """One-sigma tilt uncertainty, deg (NaN when unknown)."""
    @property
    def distance_m(self) -> float:
        """Vehicle-to-surface distance, m (NaN for the DVL-local command)."""
    @property
    def heading_limited(self) -> bool:
        """The heading is not the map's: the filter's ``max_heading_learning_deg_s`` held back a
        change of the map under the vehicle (always False for the DVL-local command)."""

@final
class UpdateReport:
    """Per-beam outcome of ``SplineTerrainFilter.update`` for ``k`` beams."""

    @property
    def status(self) -> NDArray[np.int8]:
        """(k,) ``BEAM_USED``, ``BEAM_SKIPPED``, ``BEAM_REJECTED`` or ``BEAM_PROJECTION_FAILED``."""
    @property
    def uv(self) -> NDArray[np.float64]:
        """(k, 2) parameters of each beam's projected hit (NaN if skipped)."""
    @property
    def innovation(self) -> NDArray[np.float64]:
        """(k, 3) innovation R - S(u, v), m (NaN if skipped)."""
    @property
    def nis(self) -> NDArray[np.float64]:
        """(k,) normal-innovation NIS, 1 dof (NaN if skipped)."""

@final
class SplineTerrainFilter:
    """The spline terrain Kalman filter (paper eqs. 5-9): state [vec(Px); vec(Py); vec(Pz); B], (N,)."""

    def __new__(
        cls,
        surface: SplineSurface,
        settings: FilterSettings | Mapping[str, _SettingValue] | None = None,
        *,
        covariance: ArrayLike | None = None,
        **overrides: _SettingValue,
    ) -> Self:
        """A filter whose prior mean is ``surface`` (bias zero).

        ``settings`` (a ``FilterSettings`` or a mapping of names) then keyword ``overrides``
        set the filter settings (names, units, defaults: ``FILTER_SETTINGS``);
        ``covariance`` (N, N) replaces the built prior. Raises ``InvalidInputError`` naming
        an unknown, mistyped or out-of-range setting.
        """
    @staticmethod
    def from_state(
        surface: SplineSurface,
        state: ArrayLike,
        covariance: ArrayLike,
        settings: FilterSettings | Mapping[str, _SettingValue] | None = None,
        **overrides: _SettingValue,
    ) -> SplineTerrainFilter:
        """Restore a filter from ``state`` (N,) and ``covariance`` (N, N); ``surface`` gives knots
        and degree. Settings as in the constructor."""
    def set_bias(self, bias: ArrayLike) -> None:
        """Set the bias B (3,), m, and rebuild the effective surface; for a bias held out of
        the estimate (``sigma_bias_m=0``, no random walk) and estimated elsewhere."""
    def predict(self, dt_s: float) -> None:
        """Time update over ``dt_s`` seconds (>= 0): the bias random walk."""
    def update(self, position: ArrayLike, directions: ArrayLike, ranges_m: ArrayLike) -> UpdateReport:
        """Measurement update with one ping: transducer ``position`` (3,), m; beam ``directions``
        (k, 3) world-frame unit vectors; slant ``ranges_m`` (k,), m (NaN/<= 0: no bottom lock)."""
    def update_rays_batch(
        self,
        origin: ArrayLike,
        directions: ArrayLike,
        ranges_m: ArrayLike,
        sigma_m: ArrayLike | None = None,
    ) -> UpdateReport:
        """Every ray of one ping (a multibeam swath) in one update: sensor ``origin`` (3,), m;
        ray ``directions`` (k, 3), world frame; ``ranges_m`` (k,), m (NaN/<= 0/beyond
        ``max_range_m``: skipped); ``sigma_m`` (k,) each ray's 1-sigma range noise, m (NaN/<= 0,
        or None for all: the settings' ``range_sigma_m``). The rays are projected onto the
        surface as the ping found it and gated against that prior innovation, then used
        together; equal to ``update`` for the same linearisation, no relock."""
    def command(
        self,
        position: ArrayLike,
        vehicle_heading_deg: float = 0.0,
        min_slope_deg: float = 3.0,
        footprint_radius_m: float = 0.0,
        t_s: float = math.nan,
    ) -> Command:
        """Orientation command at the vehicle ``position`` (3,), m; below ``min_slope_deg`` the
        heading holds the previous command's (or ``vehicle_heading_deg`` at first). With
        ``footprint_radius_m`` > 0 the normal is the terrain's over that disk (the camera
        footprint) around the projected point, else the normal at the point. ``t_s`` (s; NaN:
        unknown) lets the filter's ``max_heading_learning_deg_s`` bound how fast the heading
        follows a change of the map under the vehicle (``Command.heading_limited``)."""
    @property
    def surface(self) -> SplineSurface:
        """The effective surface (control points P + B), a copy."""
    @property
    def relief_sigma_m(self) -> float:
        """The relief sigma in use (the adaptive estimate, or ``relief_sigma_m``), m."""
    @property
    def noise_scale(self) -> float:
        """The adaptive estimate's factor on the position noise (1 = the stated sigmas)."""
    @property
    def bias(self) -> NDArray[np.float64]:
        """Bias B (3,), m."""
    @property
    def n_states(self) -> int:
        """Number of states N."""
    def state(self) -> NDArray[np.float64]:
        """State (N,), a copy."""
    def covariance(self) -> NDArray[np.float64]:
        """Covariance (N, N), a copy."""
    @property
    def stats(self) -> dict[str, int]:
        """Counters: used, skipped, rejected, projection_failed, diagonal_floored, relocks."""
    @property
    def config(self) -> dict[str, float | int | str]:
        """Every setting by name (``vertical_sigma_m`` resolved to the value in use)."""

@final
class SplineTerrainMap:
    """The unbounded map: the spline Kalman filter on a W x W window of control points that
    follows the vehicle over an unbounded lattice (spacing ``spacing_m``, control point (0, 0)
    at ``origin_en``), the rest in 32 x 32 tiles (docs/decisions/28-unbounded-map.md)."""

    def __new__(
        cls,
        spacing_m: float,
        origin_en: tuple[float, float],
        window_cp: int = 12,
        settings: FilterSettings | Mapping[str, _SettingValue] | None = None,
        *,
        prior: Callable[[NDArray[np.float64], NDArray[np.float64]], ArrayLike] | None = None,
        plane_point: ArrayLike | None = None,
        plane_normal: ArrayLike | None = None,
        centre_en: tuple[float, float] | None = None,
        seed: dict[str, Any] | None = None,
        **overrides: _SettingValue,
    ) -> Self:
        """A map whose window (``window_cp`` >= 6 control points a side) starts centred on
        ``centre_en`` (default ``origin_en``), m.

        ``prior(east_m (n,), north_m (n,)) -> up_m (n,)`` gives prior control-point heights
        for each new tile (NaN where it has none, e.g. outside the DEM); elsewhere the first
        window uses the plane through ``plane_point`` (3,), m, with upward ``plane_normal``
        (3,), and later windows continue their own estimate. ``seed`` (a ``snapshot()`` of a
        map on the same lattice, e.g. an earlier dive's ``map.zarr``) supplies every tile it
        has: its points at their final bias, with their marginal variances; this map's bias
        starts at zero. Settings as for ``SplineTerrainFilter``.
        """
    def set_bias(self, bias: ArrayLike) -> None:
        """Set the bias B (3,), m, and rebuild the effective surface; for a bias held out of
        the estimate (``sigma_bias_m=0``, no random walk) and estimated elsewhere."""
    def predict(self, dt_s: float) -> None:
        """Time update over ``dt_s`` seconds (>= 0): the bias random walk."""
    def update(self, position: ArrayLike, directions: ArrayLike, ranges_m: ArrayLike) -> UpdateReport:
        """Measurement update with one ping (as ``SplineTerrainFilter.update``); the window first
        follows the vehicle ``position`` (3,), m, and the ping's beam hits."""
    def update_rays_batch(
        self,
        origin: ArrayLike,
        directions: ArrayLike,
        ranges_m: ArrayLike,
        sigma_m: ArrayLike | None = None,
    ) -> UpdateReport:
        """Every ray of one ping in one update (as ``SplineTerrainFilter.update_rays_batch``);
        the window first follows the sensor ``origin`` (3,), m, and the rays' hits."""
    def command(
        self,
        position: ArrayLike,
        vehicle_heading_deg: float = 0.0,
        min_slope_deg: float = 3.0,
        footprint_radius_m: float = 0.0,
        t_s: float = math.nan,
    ) -> Command:
        """Orientation command at the vehicle ``position`` (3,), m (as ``SplineTerrainFilter.command``,
        ``footprint_radius_m`` and ``t_s`` included)."""
    def height(
        self, east_m: ArrayLike, north_m: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Heights (up, m) of the effective surface over ``east_m``, ``north_m`` (n,) and their
        one-sigma (m), from the window where inside it, else from the tiles; NaN where no tile.
        Batches of 4096 points or more run on rayon's thread pool (``RAYON_NUM_THREADS``)."""
    def surface(self, bbox: tuple[float, float, float, float]) -> SplineSurface:
        """The effective surface over ``bbox`` (east0, north0, east1, north1), m."""
    @property
    def window_surface(self) -> SplineSurface:
        """The window's effective surface (control points P + B), a copy."""
    def flush(self) -> None:
        """Write the window's control points to their tiles (before saving or exporting)."""
    @property
    def spacing_m(self) -> float:
        """Control-point spacing, m."""
    @property
    def origin_en(self) -> tuple[float, float]:
        """East, north of control point (0, 0), m."""
    @property
    def window_cp(self) -> int:
        """Control points along each side of the window."""
    @property
    def window_origin(self) -> tuple[int, int]:
        """Global lattice index (i, j) of the window's first control point."""
    @property
    def n_control_points(self) -> int:
        """Control points stored in tiles."""
    @property
    def n_window_states(self) -> int:
        """States in the window, 3 W^2 + 3."""
    @property
    def relief_sigma_m(self) -> float:
        """The relief sigma in use (the adaptive estimate, or ``relief_sigma_m``), m."""
    @property
    def noise_scale(self) -> float:
        """The adaptive estimate's factor on the position noise (1 = the stated sigmas)."""
    @property
    def bias(self) -> NDArray[np.float64]:
        """Bias B (3,), m."""
    def state(self) -> NDArray[np.float64]:
        """The window's state (3 W^2 + 3,), a copy."""
    def covariance(self) -> NDArray[np.float64]:
        """The window's covariance (N, N), a copy."""
    @property
    def stats(self) -> dict[str, int]:
        """Filter counters over the map's life (as ``SplineTerrainFilter.stats``)."""
    @property
    def map_stats(self) -> dict[str, int]:
        """The map's counters: window_moves, tiles_created, hits_outside_window."""
    @property
    def config(self) -> dict[str, float | int | str]:
        """Every setting by name (``vertical_sigma_m`` resolved to the value in use)."""
    def snapshot(self) -> dict[str, Any]:
        """Everything needed to continue the map exactly: numbers, dicts and arrays (tiles as
        ``tile_keys`` (T, 2) int64, ``tile_mean``/``tile_var`` (T, 32, 32, 3) m / m^2,
        ``tile_gain`` (T, 32, 32, 3, 3) (P = mean + gain B) and
        ``tile_source`` (T, 32, 32) uint8: 0 fallback plane, 1 prior, 2 estimated)."""
    @staticmethod
    def from_snapshot(
        snapshot: dict[str, Any],
        prior: Callable[[NDArray[np.float64], NDArray[np.float64]], ArrayLike] | None = None,
    ) -> SplineTerrainMap:
        """A map from ``snapshot()``'s dict, continuing exactly; ``prior`` serves new tiles."""
    def save(self, path: str | os.PathLike[str]) -> None:
        """Save to the ``map.zarr`` folder ``path`` (atomic; the window flushed into its tiles first)."""
    @staticmethod
    def load(
        path: str | os.PathLike[str],
        prior: Callable[[NDArray[np.float64], NDArray[np.float64]], ArrayLike] | None = None,
    ) -> SplineTerrainMap:
        """A map saved with ``save``, continuing exactly; ``prior`` serves new tiles."""
    @property
    def prior(self) -> Callable[[NDArray[np.float64], NDArray[np.float64]], ArrayLike] | None:
        """The prior callable given at construction."""

def fit_lattice_heights(
    east_m: ArrayLike,
    north_m: ArrayLike,
    up_m: ArrayLike,
    spacing_m: float,
    origin_en: tuple[float, float],
    block: tuple[int, int, int, int],
    margin_cp: int = 4,
    smoothing: float = 1e-4,
) -> NDArray[np.float64]:
    """Prior heights (nj, ni), m, of lattice control points ``block`` = (i0, j0, ni, nj) fitted
    to the DEM grid ``east_m`` (nx,), ``north_m`` (ny,), ``up_m`` (ny, nx) (NaN: no data) on
    the lattice ``spacing_m``, ``origin_en``, with ``margin_cp`` extra control points a side;
    NaN where the DEM does not cover a control point."""

def dvl_local_command(
    position: ArrayLike,
    directions: ArrayLike,
    ranges_m: ArrayLike,
    min_slope_deg: float = 3.0,
    hold_heading_deg: float = 0.0,
) -> Command:
    """The DVL-local baseline (paper fig. 2): the plane through one ping's valid hits.

    ``position`` (3,), m; ``directions`` (k, 3) world-frame beam vectors; ``ranges_m`` (k,),
    m (NaN/<= 0: no lock). Not ``valid`` with fewer than 3 or collinear hits.
    """

def command_from_normal(
    normal: ArrayLike,
    min_slope_deg: float = 3.0,
    hold_heading_deg: float = 0.0,
    heading_sigma_deg: float = ...,
    tilt_sigma_deg: float = ...,
) -> Command:
    """The command for an upward ``normal`` (3,) (normalised here; its up component must be
    positive): the spline command's conversion (heading uphill, tilt = asin(n_up), deg; below
    ``min_slope_deg`` the heading is ``hold_heading_deg`` and ``heading_held`` is set). The
    sigmas (deg; NaN: unknown) are carried as given."""

def fit_plane(points: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Least-squares plane through ``points`` (k, 3), k >= 3: (upward unit normal (3,), centroid (3,), m)."""

def plane_spline(
    site_box: ArrayLike, cp_per_km: float, normal: ArrayLike, point: ArrayLike, degree: int = 3
) -> SplineSurface:
    """Online-initialisation plane (paper sec. 4.2): a spline over ``site_box`` [e0, n0, e1, n1], m,
    at ``cp_per_km``, the plane with upward ``normal`` (3,) through ``point`` (3,), m."""

@final
class HeightGrid:
    """A regular height grid ``up_m[j, i]`` at (``east_m[i]``, ``north_m[j]``), m, bilinear in between."""

    def __new__(cls, east_m: ArrayLike, north_m: ArrayLike, up_m: ArrayLike) -> Self:
        """From evenly spaced increasing axes ``east_m`` (nx,), ``north_m`` (ny,) and ``up_m`` (ny, nx), m."""
    def ray_cast(
        self, origins: ArrayLike, directions: ArrayLike, max_range_m: float = 1.0e4
    ) -> NDArray[np.float64]:
        """First-hit ranges (n,), m, along unit ``directions`` (n, 3) from ``origins`` (n, 3);
        NaN where the ray leaves the grid or exceeds ``max_range_m``."""
    def height(self, points: ArrayLike) -> NDArray[np.float64]:
        """Bilinear heights (n,), m, at ``points`` (n, 2) east/north; NaN outside."""
    def render(
        self,
        origin: ArrayLike,
        rotation: ArrayLike,
        width: int,
        height: int,
        hfov_deg: float,
        max_range_m: float = 50.0,
        seed: int = 0,
    ) -> tuple[NDArray[np.float32], NDArray[np.float64]]:
        """Pinhole image of the grid from ``origin`` (3,), m, ``rotation`` (3, 3) camera to world.

        Returns (image (height, width), NaN where a ray misses; corners (4, 3), m: world hits
        of the top-left, top-right, bottom-right, bottom-left pixels).
        """

@final
class NormalLowPass:
    """First-order low-pass of a unit normal in time (paper fig. 2's filtered DVL-local command)."""

    def __new__(cls, tau_s: float) -> Self:
        """Time constant ``tau_s`` >= 0, s (0 passes through)."""
    def update(self, t_s: float, normal: ArrayLike) -> NDArray[np.float64]:
        """Feed the unit ``normal`` (3,) observed at ``t_s`` (s); returns the filtered normal (3,)."""

def read_pd0(data: bytes) -> dict[str, Any]:
    """Parse Teledyne RDI PD0 bytes: a dict of per-ensemble arrays (n,) / (n, 4), ``fixed`` and counters."""

@final
class Pd0Stream:
    """Incremental PD0 reader: ``feed`` chunks of any size, get the ensembles each completes."""

    def __new__(cls) -> Self:
        """An empty stream."""
    def feed(self, data: bytes) -> dict[str, Any]:
        """Append ``data``; the ensembles it completes (as ``read_pd0``; counters so far)."""
    def finish(self) -> dict[str, Any]:
        """End of the stream: the ensembles left in the buffer (a cut one counts as truncated)."""
    @property
    def buffered(self) -> int:
        """Bytes received that are not yet part of a returned ensemble."""
