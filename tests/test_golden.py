"""Golden runs: ``seaspline demo`` and a 150 s ``seaspline survey`` on soquel-4 (the slow tier)
and a 120 s soquel-4 replay (the fast tier) give the metrics stored in tests/data/golden (see
its README) key by key, and the replays give their ``commands.csv`` column by column.

Floats agree within ``RTOL`` relative plus ``ATOL`` absolute (in the quantity's own unit: deg, m,
unitless), everything else (ints, flags, strings, the ping times, NaN where NaN) exactly. Bit
equality is not portable: numpy dispatches other SIMD kernels (sin, exp, reductions) on an
AVX-512 CPU than on an AVX2 one, and the last-digit differences propagate through the filter.
Measured 2026-12-24 on this project's AMD EPYC (AVX-512) by replaying the demo with and
without ``NPY_DISABLE_CPU_FEATURES="X86_V4 AVX512_ICL"``: metrics differ by at most 3e-13
relative, commands by at most 1.9e-10 deg in heading and 9e-13 in a normal component; a
refactor that moves a result moves it by many orders more. ``.ci/run`` runs this file with
numpy's AVX-512 dispatch on, and the short replay's golden and the bit-equality test again
with it off (the demo's and the survey's goldens only with it on, for time), and
``test_flags_and_times_are_bit_equal_across_instruction_sets`` shows that what is compared
exactly really is bit-equal across the two."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from seaspline.cli import main
from seaspline.io.dive import read_columns

GOLDEN = Path(__file__).parent / "data" / "golden"
UPDATE = os.environ.get("SEASPLINE_UPDATE_GOLDEN") == "1"
RTOL = 1e-9
ATOL = 1e-9
#: commands.csv columns that are decisions, not arithmetic: compared exactly.
EXACT_COLUMNS = ("t_s", "valid", "heading_held", "off_map", "folded", "heading_limited")
#: numpy's names for its AVX-512 kernels (numpy >= 2.0 on x86-64).
NO_AVX512 = "X86_V4 AVX512_ICL AVX512_SPR"


def _flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(d, dict):
        out: dict[str, Any] = {}
        for k, v in d.items():
            out.update(_flatten(v, f"{prefix}{k}."))
        return out
    return {prefix.rstrip("."): d}


def _same(want: Any, have: Any) -> bool:
    """Equal within the tolerances for floats (element-wise for lists), exactly otherwise."""
    if isinstance(want, list) and isinstance(have, list):
        return len(want) == len(have) and all(_same(w, h) for w, h in zip(want, have, strict=True))
    if isinstance(want, float) and isinstance(have, float):
        if math.isnan(want) or math.isnan(have):
            return math.isnan(want) and math.isnan(have)
        return math.isclose(have, want, rel_tol=RTOL, abs_tol=ATOL)
    return type(want) is type(have) and bool(want == have)


def _compare(name: str, got: dict[str, Any]) -> None:
    path = GOLDEN / name
    if UPDATE:
        path.write_text(json.dumps(got, indent=2, sort_keys=True) + "\n")
        return
    want = _flatten(json.loads(path.read_text()))
    have = _flatten(got)
    assert sorted(have) == sorted(want), f"{name}: keys differ: {set(have) ^ set(want)}"
    diff = {k: (want[k], have[k]) for k in want if not _same(want[k], have[k])}
    assert not diff, f"{name}: {len(diff)} values differ beyond rtol {RTOL} (golden, now): {diff}"


def _compare_commands(name: str, got: dict[str, np.ndarray]) -> None:
    path = GOLDEN / name
    if UPDATE:
        np.savez_compressed(path, allow_pickle=False, **got)
        return
    with np.load(path) as stored:
        want = {k: stored[k] for k in stored.files}
    assert list(got) == list(want), f"{name}: columns differ: {list(want)} vs {list(got)}"
    for column, w in want.items():
        h = got[column]
        assert h.shape == w.shape, f"{name}: {column} has {h.shape[0]} rows, the golden {w.shape[0]}"
        if column in EXACT_COLUMNS:
            bad = ~((h == w) | (np.isnan(h) & np.isnan(w)))
        else:
            bad = ~np.isclose(h, w, rtol=RTOL, atol=ATOL, equal_nan=True)
        assert not bad.any(), (
            f"{name}: {column} differs in {int(bad.sum())} rows, first at row {int(np.argmax(bad))}: "
            f"golden {w[bad][:3]}, now {h[bad][:3]}"
        )


@pytest.mark.slow
def test_demo_metrics_and_commands_equal_the_golden_run(tmp_path: Path) -> None:
    assert main(["demo", "--out", str(tmp_path)]) == 0
    for init in ("dem", "online"):
        run = tmp_path / f"run_{init}"
        metrics = json.loads((run / "metrics.json").read_text())
        metrics.pop("latency_ms")  # wall-clock
        _compare(f"demo_soquel-4_{init}.json", metrics)
        _compare_commands(f"demo_soquel-4_{init}_commands.npz", read_columns(run / "commands.csv"))


@pytest.mark.slow
def test_survey_metrics_equal_the_golden_run(tmp_path: Path) -> None:
    args = ["survey", "--site", "soquel-4", "--duration-s", "150", "--out", str(tmp_path)]
    assert main(args) == 0
    _compare("survey_soquel-4_150s.json", json.loads((tmp_path / "survey_metrics.json").read_text()))


def test_a_short_dive_equals_its_golden_run(tmp_path: Path) -> None:
    """The fast tier's golden: a 120 s soquel-4 dive simulated and replayed with the defaults
    (``--cp-per-km auto``, DEM init), its metrics and every command column."""
    dive, run = tmp_path / "dive", tmp_path / "run"
    assert main(["simulate", "--site", "soquel-4", "--duration-s", "120", "--out", str(dive)]) == 0
    assert main(["run", str(dive), "--out", str(run)]) == 0
    metrics = json.loads((run / "metrics.json").read_text())
    metrics.pop("latency_ms")  # wall-clock
    _compare("short_soquel-4_120s.json", metrics)
    _compare_commands("short_soquel-4_120s_commands.npz", read_columns(run / "commands.csv"))


def _replay_short_dive(tmp_path: Path, label: str, env_extra: dict[str, str]) -> dict[str, np.ndarray]:
    """A 120 s soquel-4 dive simulated and replayed in a fresh interpreter under ``env_extra``."""
    out = tmp_path / label
    script = (
        "import sys; from seaspline.cli import main; o = sys.argv[1]; "
        "assert main(['simulate', '--site', 'soquel-4', '--duration-s', '120', '--out', o + '/dive']) == 0; "
        "assert main(['run', o + '/dive', '--out', o + '/run', '--cp-per-km', '50']) == 0"
    )
    env = {**os.environ, **env_extra}
    done = subprocess.run([sys.executable, "-c", script, str(out)], env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    return read_columns(out / "run" / "commands.csv")


@pytest.mark.slow
def test_flags_and_times_are_bit_equal_across_instruction_sets(tmp_path: Path) -> None:
    """The columns compared exactly are bit-equal with numpy's AVX-512 kernels on and off, and the
    arithmetic columns agree within the tolerances (on a CPU without AVX-512 both runs use the
    same kernels and agree trivially)."""
    from numpy._core._multiarray_umath import __cpu_dispatch__  # type: ignore[import-not-found]

    unknown = set(NO_AVX512.split()) - set(__cpu_dispatch__)
    if unknown:
        names = sorted(unknown)
        pytest.skip(f"this numpy ({np.__version__}) names its kernels otherwise: {names} not dispatched")
    # The default run with numpy's own choice, whatever the environment asks.
    with_avx512 = _replay_short_dive(tmp_path, "default", {"NPY_DISABLE_CPU_FEATURES": ""})
    without = _replay_short_dive(tmp_path, "no-avx512", {"NPY_DISABLE_CPU_FEATURES": NO_AVX512})
    assert list(with_avx512) == list(without)
    for column, a in with_avx512.items():
        b = without[column]
        if column in EXACT_COLUMNS:
            assert np.array_equal(a, b, equal_nan=True), column
        else:
            assert np.allclose(a, b, rtol=RTOL, atol=ATOL, equal_nan=True), column
