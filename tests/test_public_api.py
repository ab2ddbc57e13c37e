"""The public API: everything in ``seaspline.__all__`` imports, and each class and function
has a docstring (constants are explained in the package docstring)."""

from __future__ import annotations

import importlib
import inspect
import subprocess
import sys

import pytest

import seaspline


def test_everything_in_all_imports_and_is_documented() -> None:
    assert len(seaspline.__all__) == len(set(seaspline.__all__))
    undocumented = []
    for name in seaspline.__all__:
        obj = getattr(seaspline, name)  # raises if __all__ names something missing
        if inspect.isclass(obj) or callable(obj):
            doc = inspect.getdoc(obj)
            if not doc or (inspect.isclass(obj) and doc == inspect.getdoc(object)):
                undocumented.append(name)
        else:
            assert name in (seaspline.__doc__ or ""), (
                f"constant {name} not explained in the package docstring"
            )
    assert not undocumented, undocumented


def test_every_subpackage_imports_and_has_a_docstring() -> None:
    for mod in ("io", "replay", "closedloop", "sim", "report", "cli", "errors", "frames", "settings", "demo"):
        m = importlib.import_module(f"seaspline.{mod}")
        assert m.__doc__, mod


def test_every_exception_is_a_seaspline_error() -> None:
    for name in seaspline.__all__:
        obj = getattr(seaspline, name)
        if inspect.isclass(obj) and issubclass(obj, BaseException):
            assert issubclass(obj, seaspline.SeasplineError), name


def test_the_command_line_starts_without_the_numerical_stack() -> None:
    # `seaspline --help`, `sites` and the error types must not pay for scipy, zarr, the
    # simulator and the replay's pipeline (about four seconds on the CI machines): the package
    # loads them on first use.
    heavy = ("scipy", "zarr", "rasterio", "seaspline.sim.dive", "seaspline.replay.pipeline")
    code = (
        "import contextlib, io, sys\n"
        "from seaspline.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):\n"
        "    main(['--help'])\n"
        "main(['sites'])\n"
        f"print(sorted(m for m in {heavy!r} if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    assert out.stdout.strip().splitlines()[-1] == "[]", out.stdout
    assert "soquel-4" in out.stdout
    assert "not_a_name" not in dir(seaspline)
    assert {"run_dive", "read_dive", "SurveyConfig"} <= set(dir(seaspline))
    with pytest.raises(AttributeError, match="not_a_name"):
        _ = seaspline.not_a_name
