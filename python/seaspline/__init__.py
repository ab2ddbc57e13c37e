"""seaspline: keep a survey camera perpendicular to non-planar seafloor.

The numerical core is Rust (``seaspline._core``: spline surfaces, projection, the spline
Kalman filter, the orientation command); this package re-exports it and adds file formats
(:mod:`seaspline.io`), the causal replay (:mod:`seaspline.replay`), the closed-loop survey
(:mod:`seaspline.closedloop`), the simulator (:mod:`seaspline.sim`), reports
(:mod:`seaspline.report`) and the command line (:mod:`seaspline.cli`). docs/architecture.md
walks from a DVL ping to a heading command.

``BEAM_USED``, ``BEAM_SKIPPED``, ``BEAM_REJECTED`` and ``BEAM_PROJECTION_FAILED`` are the
per-beam status codes of ``UpdateReport.status`` (0-3); ``__version__`` is the package version.
"""

import importlib as _importlib
from typing import TYPE_CHECKING as _TYPE_CHECKING
from typing import Any as _Any

from seaspline._core import (
    BEAM_PROJECTION_FAILED,
    BEAM_REJECTED,
    BEAM_SKIPPED,
    BEAM_USED,
    Command,
    HeightGrid,
    IntersectionResult,
    NormalLowPass,
    ProjectionResult,
    SplineSurface,
    SplineTerrainFilter,
    SplineTerrainMap,
    UpdateReport,
    __version__,
    clamped_uniform_knots,
    command_from_normal,
    dvl_local_command,
    fit_plane,
    greville_abscissae,
    n_ctrl_for_extent,
    plane_spline,
)
from seaspline.errors import (
    DemError,
    DiveFormatError,
    DomainError,
    FilterError,
    FilterFileError,
    FitError,
    InvalidInputError,
    KnotVectorError,
    MapStoreError,
    OutOfOrderTimeError,
    OutputFolderError,
    Pd0Error,
    PipelineError,
    ReportError,
    SeasplineError,
    SettingsError,
    UnknownSiteError,
)

if _TYPE_CHECKING:
    from seaspline.closedloop.loop import SurveyConfig, run_survey
    from seaspline.io.dive import Dive, read_dive, write_dive
    from seaspline.io.filter_file import load_filter, save_filter
    from seaspline.io.map_store import load_map, save_map
    from seaspline.replay.config import RunConfig
    from seaspline.replay.pipeline import RunResult, run_dive
    from seaspline.settings import FilterSettings
    from seaspline.sim.dive import SimConfig, simulate_dive

# The library's Python layers load on first use: the command line and the error types
# then start without scipy, zarr and the simulator (`seaspline --help` 4.5 -> 0.95 s on the
# CI machine, 2026-12-22; docs/decisions/26-layout-settings-errors.md).
_LAZY = {
    "Dive": "seaspline.io.dive",
    "FilterSettings": "seaspline.settings",
    "RunConfig": "seaspline.replay.config",
    "RunResult": "seaspline.replay.pipeline",
    "SimConfig": "seaspline.sim.dive",
    "SurveyConfig": "seaspline.closedloop.loop",
    "load_filter": "seaspline.io.filter_file",
    "load_map": "seaspline.io.map_store",
    "read_dive": "seaspline.io.dive",
    "run_dive": "seaspline.replay.pipeline",
    "run_survey": "seaspline.closedloop.loop",
    "save_filter": "seaspline.io.filter_file",
    "save_map": "seaspline.io.map_store",
    "simulate_dive": "seaspline.sim.dive",
    "write_dive": "seaspline.io.dive",
}


def __getattr__(name: str) -> _Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'seaspline' has no attribute {name!r}")
    value = getattr(_importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    # Tab completion sees the names loaded on first use too (and not the private helpers).
    return sorted({n for n in globals() if not n.startswith("_") or n.startswith("__")} | set(__all__))


__all__ = [
    "BEAM_PROJECTION_FAILED",
    "BEAM_REJECTED",
    "BEAM_SKIPPED",
    "BEAM_USED",
    "Command",
    "DemError",
    "Dive",
    "DiveFormatError",
    "DomainError",
    "FilterError",
    "FilterFileError",
    "FilterSettings",
    "FitError",
    "HeightGrid",
    "IntersectionResult",
    "InvalidInputError",
    "KnotVectorError",
    "MapStoreError",
    "NormalLowPass",
    "OutOfOrderTimeError",
    "OutputFolderError",
    "Pd0Error",
    "PipelineError",
    "ProjectionResult",
    "ReportError",
    "RunConfig",
    "RunResult",
    "SeasplineError",
    "SettingsError",
    "SimConfig",
    "SplineSurface",
    "SplineTerrainFilter",
    "SplineTerrainMap",
    "SurveyConfig",
    "UnknownSiteError",
    "UpdateReport",
    "__version__",
    "clamped_uniform_knots",
    "command_from_normal",
    "dvl_local_command",
    "fit_plane",
    "greville_abscissae",
    "load_filter",
    "load_map",
    "n_ctrl_for_extent",
    "plane_spline",
    "read_dive",
    "run_dive",
    "run_survey",
    "save_filter",
    "save_map",
    "simulate_dive",
    "write_dive",
]
