"""A dive's ``truth/`` folder (simulated dives, docs/formats.md): checked before the metrics or
the report read it. A ``truth/`` that is not seaspline's (another tool's files under the same
names, a damaged or partial copy, a truth of other samples) is ignored with a
:class:`TruthWarning` naming what is wrong, and the result says so (``metrics.json``
``truth_ignored``): the truth only scores a run, the replay never reads it."""

from __future__ import annotations

import csv
import json
import warnings
import zipfile
from pathlib import Path

import numpy as np

TERRAIN_FILE = "truth_terrain.npz"
SAMPLES_FILE = "truth_samples.csv"
SETTINGS_FILE = "truth.json"
#: The columns of ``truth_samples.csv`` the metrics read.
SAMPLE_COLUMNS = ("t_s", "east_m", "north_m", "up_m")


class TruthWarning(UserWarning):
    """A dive's ``truth/`` cannot be used and is ignored."""


def _axis_problem(name: str, axis: np.ndarray) -> str | None:
    """Why ``axis`` is not an evenly spaced increasing 1-D grid axis (m), or None."""
    if axis.ndim != 1 or len(axis) < 2 or not np.issubdtype(axis.dtype, np.number):
        return f"{name} is not a 1-D numeric axis of at least 2 values (shape {axis.shape})"
    step = np.diff(axis.astype(float))
    if not (np.all(np.isfinite(axis)) and np.all(step > 0)):
        return f"{name} is not finite and increasing"
    if not np.allclose(step, step[0], rtol=1e-6, atol=0.0):
        return f"{name} is not evenly spaced"
    return None


def terrain_problem(path: Path) -> str | None:
    """Why ``truth_terrain.npz`` at ``path`` is not a true terrain grid (``east_m`` (nx,),
    ``north_m`` (ny,) evenly spaced at one step, m; ``up_m`` and optional ``smooth_m`` (ny, nx),
    m, finite), or None."""
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: np.asarray(z[k]) for k in ("east_m", "north_m", "up_m", "smooth_m") if k in z.files}
            files = list(z.files)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        return f"{path.name} cannot be read ({type(exc).__name__}: {exc})"
    missing = [k for k in ("east_m", "north_m", "up_m") if k not in arrays]
    if missing:
        return f"{path.name} has no {', '.join(missing)} (it holds {', '.join(files) or 'nothing'})"
    e, n = arrays["east_m"], arrays["north_m"]
    problem = _axis_problem("east_m", e) or _axis_problem("north_m", n)
    if problem:
        return f"{path.name}: {problem}"
    if not np.isclose(e[1] - e[0], n[1] - n[0], rtol=1e-6):
        return f"{path.name}: east_m and north_m have different spacings"
    for key in ("up_m", "smooth_m"):
        a = arrays.get(key)
        if a is None:
            continue
        if a.shape != (len(n), len(e)):
            return f"{path.name}: {key} has shape {a.shape}, not (north_m, east_m) = {(len(n), len(e))}"
        if not (np.issubdtype(a.dtype, np.number) and np.all(np.isfinite(a))):
            return f"{path.name}: {key} is not all finite numbers"
    return None


def samples_problem(path: Path, n_samples: int) -> str | None:
    """Why ``truth_samples.csv`` at ``path`` is not the truth of a dive of ``n_samples``
    samples (one row per sample, :data:`SAMPLE_COLUMNS` numbers), or None."""
    try:
        with open(path, newline="", encoding="utf-8") as f:
            reader = csv.reader(f)
            header = next(reader, [])
            missing = [c for c in SAMPLE_COLUMNS if c not in header]
            if missing:
                return f"{path.name} has no column {', '.join(missing)}"
            idx = [header.index(c) for c in SAMPLE_COLUMNS]
            rows = 0
            for line, row in enumerate(reader, start=2):
                if not row:
                    continue
                try:
                    [float(row[i]) for i in idx]
                except (IndexError, ValueError):
                    return f"{path.name}:{line}: not {len(header)} numbers"
                rows += 1
    except (OSError, UnicodeDecodeError) as exc:
        return f"{path.name} cannot be read ({type(exc).__name__}: {exc})"
    if rows != n_samples:
        return f"{path.name} has {rows} rows for the dive's {n_samples} samples"
    return None


def settings_problem(path: Path) -> str | None:
    """Why ``truth.json`` at ``path`` (optional) cannot be read for its ``dem_offset_m``
    ([east, north], m), or None."""
    if not path.exists():
        return None
    try:
        settings = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        return f"{path.name} cannot be read ({type(exc).__name__}: {exc})"
    offset = settings.get("dem_offset_m", [0.0, 0.0]) if isinstance(settings, dict) else None
    ok = (
        isinstance(offset, list)
        and len(offset) == 2
        and all(isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) for v in offset)
    )
    return None if ok else f"{path.name}: dem_offset_m is not two finite numbers"


def truth_problem(truth_dir: Path, n_samples: int) -> str | None:
    """Why the ``truth/`` folder ``truth_dir`` cannot score a dive of ``n_samples`` samples,
    or None when it can (or there is no ``truth/``)."""
    if not truth_dir.is_dir():
        return None
    terrain, samples = truth_dir / TERRAIN_FILE, truth_dir / SAMPLES_FILE
    missing = [p.name for p in (terrain, samples) if not p.is_file()]
    if missing:
        return f"it has no {' and no '.join(missing)}"
    return (
        terrain_problem(terrain)
        or samples_problem(samples, n_samples)
        or settings_problem(truth_dir / SETTINGS_FILE)
    )


def usable_truth(dive_path: Path, n_samples: int) -> tuple[Path | None, str | None]:
    """The dive's ``truth/`` folder when it can be used, and why not otherwise (after a
    :class:`TruthWarning` saying so): (folder, None), (None, reason), or (None, None)
    without a ``truth/``."""
    truth_dir = dive_path / "truth"
    problem = truth_problem(truth_dir, n_samples)
    if problem is not None:
        warnings.warn(
            f"{truth_dir}: not a seaspline truth ({problem}); ignored, the result has no truth metrics",
            TruthWarning,
            stacklevel=2,
        )
        return None, problem
    return (truth_dir if truth_dir.is_dir() else None), None
