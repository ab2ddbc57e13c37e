"""The commands' BLAS thread limit (seaspline.blas_threads)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from threadpoolctl import threadpool_info, threadpool_limits

from seaspline.blas_threads import THREADS_ENV, blas_threads, limit_blas_threads
from seaspline.errors import SettingsError


def _blas_threads_now() -> set[int]:
    return {int(p["num_threads"]) for p in threadpool_info() if p["user_api"] == "blas"}


def test_the_limit_reaches_the_loaded_blas_and_the_variable_sets_it(monkeypatch: pytest.MonkeyPatch) -> None:
    with threadpool_limits(None):  # restored after the test
        monkeypatch.setenv(THREADS_ENV, "2")
        assert limit_blas_threads() == 2
        assert _blas_threads_now() == {2}
        monkeypatch.delenv(THREADS_ENV)
        assert limit_blas_threads() == 1
        assert _blas_threads_now() == {1}


@pytest.mark.parametrize("raw", ["0", "-3", "two", "1.5"])
def test_a_bad_thread_count_is_refused_with_its_name(monkeypatch: pytest.MonkeyPatch, raw: str) -> None:
    monkeypatch.setenv(THREADS_ENV, raw)
    with pytest.raises(SettingsError, match=THREADS_ENV):
        blas_threads()


def test_a_command_runs_its_blas_on_one_thread() -> None:
    # A fresh interpreter: what `seaspline ...` does before its work.
    code = (
        "from seaspline.cli.parser import main;"
        "from threadpoolctl import threadpool_info; main(['sites']);"
        "print(sorted({p['num_threads'] for p in threadpool_info() if p['user_api'] == 'blas'}))"
    )
    env = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    env.pop(THREADS_ENV, None)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    assert out.stdout.strip().splitlines()[-1] == "[1]", out.stdout
