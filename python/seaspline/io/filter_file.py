"""Save and restore a spline Kalman filter (state, covariance, settings) so a dive can
resume. Format ``seaspline-filter/1``: a NumPy ``.npz`` archive with ``format``,
``knots_u``, ``knots_v``, ``degree``, ``shape``, ``state`` (N,), ``covariance`` (N, N) and
``config`` (JSON of the constructor's keyword arguments)."""

from __future__ import annotations

import json
import os
import tokenize
import zipfile
import zlib
from pathlib import Path

import numpy as np

from seaspline._core import SplineSurface, SplineTerrainFilter
from seaspline.errors import FilterFileError
from seaspline.io.atomic import atomic_path

FORMAT = "seaspline-filter/1"


def save_filter(f: SplineTerrainFilter, path: str | os.PathLike[str]) -> None:
    """Write ``f`` to ``path`` atomically."""
    s = f.surface
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez(
            tmp,
            format=np.array(FORMAT),
            knots_u=s.knots_u,
            knots_v=s.knots_v,
            degree=np.array(s.degree),
            shape=np.array(s.shape),
            state=f.state(),
            covariance=f.covariance(),
            config=np.array(json.dumps(dict(f.config))),
        )


def load_filter(path: str | os.PathLike[str]) -> SplineTerrainFilter:
    """Read a filter written by :func:`save_filter`."""
    p = Path(path)
    try:
        with np.load(p, allow_pickle=False) as z:
            fmt = str(z["format"])
            if fmt != FORMAT:
                raise FilterFileError(f"{p}: unknown format {fmt!r}; this version reads {FORMAT!r}")
            nu, nv = (int(v) for v in z["shape"])
            degree = int(z["degree"])
            state = z["state"]
            n_cp = nu * nv
            # Control points P + B rebuilt from the state (only knots/degree are used).
            b = state[3 * n_cp :]
            cp = np.stack([state[d * n_cp : (d + 1) * n_cp] + b[d] for d in range(3)], axis=-1)
            cp = cp.reshape(nv, nu, 3).transpose(1, 0, 2)
            surface = SplineSurface(z["knots_u"], z["knots_v"], cp, degree=degree)
            config = json.loads(str(z["config"]))
            return SplineTerrainFilter.from_state(surface, state, z["covariance"], **config)
    except (
        OSError,
        KeyError,
        ValueError,
        EOFError,
        zipfile.BadZipFile,
        zlib.error,
        NotImplementedError,
        SyntaxError,
        tokenize.TokenError,
    ) as exc:
        # NotImplementedError: a damaged zip entry naming a compression method zipfile lacks;
        # SyntaxError / TokenError: a damaged .npy header (numpy parses it as a literal).
        raise FilterFileError(f"{p}: cannot read filter file ({exc})") from exc
