"""Coverage-guided fuzzing with atheris (libFuzzer for Python): the fuzzer's bytes replace one
file of a target's seed (the readers of :mod:`seaspline.reliability.targets`; for the PD0
target the bytes go through the Python wrapper into the Rust parser), with the Python readers
instrumented so inputs that reach new branches are kept and mutated further. Every input is
judged by the same outcome rule as the random fuzzer (:mod:`seaspline.reliability.outcome`);
an input that breaks it raises, and atheris saves it as a crash file.

Run as ``python -m seaspline.reliability coverage --target NAME --runs N --out DIR``: each
target runs in its own process (libFuzzer exits the process when it is done) with the seed's
file as the starting corpus.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

from seaspline.errors import BrokenRuleError

#: The targets that take one file's bytes (a folder target: the file the bytes replace).
FILE_OF: dict[str, str | None] = {
    "dive": "samples.csv",
    "dem_asc": None,
    "filter": None,
    "waterlinked": None,
    "pd0": None,
}


class CoverageRun(NamedTuple):
    target: str
    runs: int
    returncode: int
    #: libFuzzer's last status line (coverage and corpus figures).
    last_status: str
    crash_files: list[str]


def prepare(target_name: str, corpus: Path) -> Callable[[bytes], None]:
    """The one-input test of ``target_name``; the seed is written (into ``corpus`` too when it
    is empty) and read once, so every module the reader imports is loaded here (inside the
    child's instrumenting import hook)."""
    from seaspline.reliability.fuzz import _judge_expected, _names
    from seaspline.reliability.outcome import FAILURES, check_call
    from seaspline.reliability.targets import TARGETS

    target = TARGETS[target_name]
    work = Path(tempfile.mkdtemp(prefix=f"seaspline-cov-{target_name}-"))
    (work / "seed").mkdir()
    seed_path = target.make_seed(work / "seed")
    inner = FILE_OF[target_name]
    victim = seed_path / inner if inner is not None else seed_path
    corpus.mkdir(parents=True, exist_ok=True)
    if not any(corpus.iterdir()):
        shutil.copyfile(victim, corpus / "seed")
    scratch = work / "scratch"
    check_call(lambda: target.read(seed_path, work), ())

    def one(data: bytes) -> None:
        victim.write_bytes(data)
        if scratch.exists():
            shutil.rmtree(scratch)
        scratch.mkdir()
        outcome = check_call(lambda: target.read(seed_path, scratch), _names(target, victim), timeout_s=10.0)
        outcome = _judge_expected(target, outcome)
        if outcome.kind in FAILURES:
            raise BrokenRuleError(f"{outcome.kind}: {outcome.detail}")

    return one


def fuzz(one: Callable[[bytes], None], corpus: Path, runs: int, seed: int) -> None:
    """Run atheris on ``one`` (never returns: libFuzzer exits the process)."""
    import atheris

    atheris.Setup(
        [sys.argv[0], f"-runs={runs}", f"-seed={seed}", "-max_len=65536", "-timeout=20", str(corpus)], one
    )
    atheris.Fuzz()


#: The child process: the package is imported inside atheris's import hook, so every
#: ``seaspline`` module is instrumented (and nothing else, which keeps start-up short).
CHILD = """
import sys
from pathlib import Path
import atheris
with atheris.instrument_imports(include=["seaspline"]):
    from seaspline.reliability.coverage_fuzz import fuzz, prepare
    one = prepare(sys.argv[1], Path(sys.argv[2]))
fuzz(one, Path(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]))
"""


def run(target: str, runs: int, out: Path, seed: int = 1) -> CoverageRun:
    """Fuzz ``target`` for ``runs`` inputs in a subprocess; crash inputs land in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    corpus = out / f"corpus-{target}"
    proc = subprocess.run(
        [sys.executable, "-c", CHILD, target, str(corpus), str(runs), str(seed)],
        cwd=out,
        capture_output=True,
        text=True,
        timeout=3600,
    )
    lines = [ln for ln in proc.stderr.splitlines() if ln[:2].startswith("#") and ln[1:2].isdigit()]
    crashes = sorted(p.name for p in out.glob("crash-*"))
    (out / f"{target}.log").write_text(proc.stderr)
    return CoverageRun(target, runs, proc.returncode, lines[-1] if lines else "", crashes)
