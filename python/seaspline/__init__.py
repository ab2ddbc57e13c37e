"""seaspline: keep a survey camera perpendicular to non-planar seafloor.

The numerical core lives in Rust (``seaspline._core``); this package re-exports it and adds
file formats, the command line and benchmarks.
"""

from seaspline._core import (
    DomainError,
    FitError,
    IntersectionResult,
    InvalidInputError,
    KnotVectorError,
    ProjectionResult,
    SeasplineError,
    SplineSurface,
    __version__,
    clamped_uniform_knots,
    greville_abscissae,
    n_ctrl_for_extent,
)

__all__ = [
    "DomainError",
    "FitError",
    "IntersectionResult",
    "InvalidInputError",
    "KnotVectorError",
    "ProjectionResult",
    "SeasplineError",
    "SplineSurface",
    "__version__",
    "clamped_uniform_knots",
    "greville_abscissae",
    "n_ctrl_for_extent",
]
