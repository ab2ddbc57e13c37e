"""Every seaspline exception, in one hierarchy under :class:`SeasplineError`.

The Rust core raises the first group (mapped in ``crates/seaspline-py/src/error.rs``); the
Python package raises the rest. A bad argument to the library's own API (a negative time
constant, a wrong count) stays a ``ValueError``, as in numpy and scipy: it is a caller's bug,
not bad input. The command line catches :class:`SeasplineError` (and
``OSError`` for files) and prints one line; anything else is a bug and shows a traceback.
"""

from __future__ import annotations

import os

from seaspline._core import (
    DomainError,
    FilterError,
    FitError,
    InvalidInputError,
    KnotVectorError,
    SeasplineError,
)


class SettingsError(SeasplineError, ValueError):
    """An unknown setting name or a value of the wrong type (``--set``, a saved config)."""


class DiveFormatError(SeasplineError):
    """A dive file that is missing, malformed or inconsistent; the message says where
    (``path:line column 'name'``)."""

    def __init__(
        self, path: str | os.PathLike[str], message: str, line: int | None = None, column: str | None = None
    ) -> None:
        where = str(path)
        if line is not None:
            where += f":{line}"
        if column is not None:
            where += f" column {column!r}"
        super().__init__(f"{where}: {message}")
        self.path, self.line, self.column = str(path), line, column


class SensorFormatError(SeasplineError):
    """A sensor store (dive.json ``sensors`` and its array files, ``seaspline.io.sensors``) that
    is missing, malformed or inconsistent; the message names the file and the offending value."""

    def __init__(self, path: str | os.PathLike[str], message: str) -> None:
        super().__init__(f"{path}: {message}")
        self.path = str(path)


class MultibeamError(SeasplineError):
    """A multibeam log (XTF, GSF) that cannot be imported: unreadable, damaged or truncated,
    without bathymetry pings or navigation; the message names the file."""


class DemError(SeasplineError):
    """A DEM raster that cannot be read or has no usable cells."""


class Pd0Error(SeasplineError):
    """A PD0 file that cannot be imported (no ensembles, no bottom track, bad header)."""


class RosbagError(SeasplineError):
    """A ROS bag that cannot be imported: unreadable or truncated, no usable DVL topic, a
    topic that is not there or of the wrong type."""


class NoHeadingError(RosbagError):
    """A ROS bag with no orientation on any topic, imported without ``--assume-heading-deg``."""


class McapExportError(SeasplineError):
    """A result that cannot be exported as MCAP (no commands, no map, unknown dive)."""


class FoxgloveLiveError(SeasplineError):
    """The live Foxglove server cannot start (port in use, bad host)."""


class FilterFileError(SeasplineError):
    """A filter file that is missing, truncated, or of an unknown format version."""


class MapStoreError(SeasplineError):
    """A map store (``map.zarr``) that is missing, incomplete, or of an unknown format."""


class PipelineError(SeasplineError):
    """The replay cannot run on this input (e.g. no DEM for ``--init dem``)."""


class ReportError(SeasplineError):
    """A report cannot be made from these result folders."""


class BatchError(SeasplineError):
    """A batch that cannot start or a batch result folder that cannot be read (no dives in the
    archive, a bad ``--set NAME=V1,V2``, results that cannot be merged)."""


class UnknownSiteError(SeasplineError):
    """A built-in site name that does not exist."""


class OutOfOrderTimeError(SeasplineError, ValueError):
    """A sample whose time is before the previous sample's."""


__all__ = [
    "BatchError",
    "BrokenRuleError",
    "CaseTimeoutError",
    "DemError",
    "DiveFormatError",
    "DomainError",
    "FilterError",
    "FilterFileError",
    "FitError",
    "FoxgloveLiveError",
    "InvalidInputError",
    "KnotVectorError",
    "LiveConfigError",
    "MapStoreError",
    "McapExportError",
    "MultibeamError",
    "NoHeadingError",
    "OutOfOrderTimeError",
    "OutputFolderError",
    "Pd0Error",
    "PipelineError",
    "ReportError",
    "RosbagError",
    "SeasplineError",
    "SensorFormatError",
    "SettingsError",
    "SharedDataNotFoundError",
    "UnknownSiteError",
    "UsblFormatError",
    "WaterLinkedFormatError",
]


class OutputFolderError(SeasplineError):
    """An output folder that may not be replaced: it is or holds an input of the same command,
    it is a file, or it holds something other than an output of the same kind."""


class SharedDataNotFoundError(SeasplineError, FileNotFoundError):
    """A third-party recording the fuzz seeds copy (``shared/data``) is not where
    ``SEASPLINE_DATA`` or the source checkout says; the message names the path searched."""


class UsblFormatError(SeasplineError, ValueError):
    """A line that is not a usable NMEA GGA sentence."""


class LiveConfigError(SeasplineError, ValueError):
    """A live input or output named in a way seaspline cannot use."""


class WaterLinkedFormatError(SeasplineError, ValueError):
    """A line that is not a Water Linked report (bad JSON, missing or wrong-typed field)."""


# The reliability harness's own signals: deliberately not SeasplineError, so the outcome rule
# (a clear SeasplineError or OSError) can never take a hang or a broken rule for a clear error.
class CaseTimeoutError(Exception):
    """A case ran past its time limit (raised by the alarm of
    :func:`seaspline.reliability.outcome.time_limit`)."""


class BrokenRuleError(Exception):
    """An input broke the outcome rule (atheris saves it as a crash)."""
