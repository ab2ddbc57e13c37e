"""seaspline: keep a survey camera perpendicular to non-planar seafloor.

The numerical core lives in Rust (``seaspline._core``); this package re-exports it and adds
file formats, the command line and benchmarks.
"""

from seaspline._core import (
    BEAM_PROJECTION_FAILED,
    BEAM_REJECTED,
    BEAM_SKIPPED,
    BEAM_USED,
    Command,
    DomainError,
    FilterError,
    FitError,
    HeightGrid,
    IntersectionResult,
    InvalidInputError,
    KnotVectorError,
    ProjectionResult,
    SeasplineError,
    SplineSurface,
    SplineTerrainFilter,
    UpdateReport,
    __version__,
    clamped_uniform_knots,
    dvl_local_command,
    fit_plane,
    greville_abscissae,
    n_ctrl_for_extent,
    plane_spline,
)

__all__ = [
    "BEAM_PROJECTION_FAILED",
    "BEAM_REJECTED",
    "BEAM_SKIPPED",
    "BEAM_USED",
    "Command",
    "DomainError",
    "FilterError",
    "FitError",
    "HeightGrid",
    "IntersectionResult",
    "InvalidInputError",
    "KnotVectorError",
    "ProjectionResult",
    "SeasplineError",
    "SplineSurface",
    "SplineTerrainFilter",
    "UpdateReport",
    "__version__",
    "clamped_uniform_knots",
    "dvl_local_command",
    "fit_plane",
    "greville_abscissae",
    "n_ctrl_for_extent",
    "plane_spline",
]
