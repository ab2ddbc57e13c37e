"""The fuzz loop: damaged copies of each target's seed through its reader (every case) and
its command line (a fixed sample), for a time budget; failures are saved with a reproducer.
Each reader case runs in a forked process of its own (:mod:`.case_process`) and each command in
a subprocess, both with their peak RSS measured: beyond
:data:`~seaspline.reliability.memory.RSS_BOUND_MB` the case is a ``memory`` failure."""

from __future__ import annotations

import json
import math
import random
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

from seaspline.reliability.case_process import run_reader_case
from seaspline.reliability.cli_check import check_cli
from seaspline.reliability.memory import RSS_BOUND_MB
from seaspline.reliability.outcome import FAILURES, Outcome
from seaspline.reliability.targets import TARGETS, Target, damaged_copy


@dataclass
class Tally:
    """Counts for one target."""

    cases: int = 0
    cli_cases: int = 0
    ok: int = 0
    errors: int = 0
    crash: int = 0
    hang: int = 0
    violation: int = 0
    memory: int = 0
    #: The largest peak RSS growth of a reader call, and the largest peak RSS of a command, MB.
    reader_peak_rss_mb: float = 0.0
    cli_peak_rss_mb: float = 0.0
    #: Distinct failure signatures (first line of the detail) seen.
    signatures: dict[str, int] = field(default_factory=dict)

    def add(self, outcome: Outcome) -> None:
        """Count ``outcome``."""
        if outcome.kind == "ok":
            self.ok += 1
        elif outcome.kind == "error":
            self.errors += 1
        else:
            setattr(self, outcome.kind, getattr(self, outcome.kind) + 1)
            sig = f"{outcome.kind}: {outcome.detail.splitlines()[0][:160]}"
            self.signatures[sig] = self.signatures.get(sig, 0) + 1

    def add_peak(self, where: str, outcome: Outcome) -> None:
        """Keep the largest peak RSS of ``where`` (``reader`` or a command)."""
        if math.isnan(outcome.peak_rss_mb):
            return
        name = "reader_peak_rss_mb" if where == "reader" else "cli_peak_rss_mb"
        setattr(self, name, max(getattr(self, name), outcome.peak_rss_mb))

    @property
    def failures(self) -> int:
        """Cases that broke the rule (crash, hang, violation, memory)."""
        return self.crash + self.hang + self.violation + self.memory


def _names(target: Target, damaged: Path) -> tuple[str, ...]:
    """What an error message must contain: the damaged input's name (nothing for line parsers)."""
    return () if target.expected else (damaged.name,)


def _judge_expected(target: Target, outcome: Outcome) -> Outcome:
    if target.expected and outcome.kind == "error":
        cls = outcome.detail.split(":", 1)[0]
        if cls not in target.expected:
            detail = f"{cls} is not one of {', '.join(target.expected)}: {outcome.detail}"
            return Outcome("crash", detail, outcome.peak_rss_mb)
    return outcome


def _judge_memory(outcome: Outcome) -> Outcome:
    """A reader call that kept the rule but grew its process beyond the bound is a failure."""
    if outcome.kind in ("ok", "error") and outcome.peak_rss_mb > RSS_BOUND_MB:
        what = f"peak RSS growth {outcome.peak_rss_mb:.0f} MB > {RSS_BOUND_MB:.0f} MB"
        return Outcome("memory", f"{what} ({outcome.kind}: {outcome.detail[:200]})", outcome.peak_rss_mb)
    return outcome


def run_case(
    target: Target, seed: Path, seeds_dir: Path, case_dir: Path, rng: random.Random, with_cli: bool
) -> list[tuple[str, str, Outcome]]:
    """One damaged input through the reader (and the command line when ``with_cli``):
    [(where, damage, outcome)]."""
    damaged, how = damaged_copy(target, seed, case_dir / "input", rng)
    scratch = case_dir / "scratch"
    scratch.mkdir(exist_ok=True)
    out: list[tuple[str, str, Outcome]] = []
    result = run_reader_case(target.read, damaged, scratch, _names(target, damaged))
    out.append(("reader", how, _judge_memory(_judge_expected(target, result))))
    if result.kind == "error" and (scratch / "dive").exists():
        left = Outcome("violation", f"partial output left: {result.detail}", result.peak_rss_mb)
        out[-1] = ("reader", how, left)
    if with_cli and target.cli is not None:
        res = case_dir / "result"
        argv = target.cli(damaged, res, seeds_dir)
        out.append(("cli " + " ".join(argv[:2]), how, check_cli(argv, res, (damaged.name,))))
    return out


def fuzz(
    out: Path,
    minutes: float,
    seed: int = 0,
    targets: list[str] | None = None,
    max_cases: int | None = None,
    cli_every: int = 10,
) -> dict[str, Tally]:
    """Fuzz ``targets`` (default all) round-robin for ``minutes`` (or ``max_cases`` per
    target); every ``cli_every``-th case also runs the command line. Failures are kept in
    ``out/failures/TARGET-CASE/`` (the damaged input and ``outcome.json``); the counts go to
    ``out/summary.json``."""
    names = targets or list(TARGETS)
    out.mkdir(parents=True, exist_ok=True)
    seeds_dir = out / "seeds"
    shutil.rmtree(seeds_dir, ignore_errors=True)
    seeds_dir.mkdir()
    seed_paths = {n: TARGETS[n].make_seed(seeds_dir) for n in names}
    from seaspline.reliability import seeds as seed_mod

    if any(TARGETS[n].cli is not None for n in names):  # the commands need a dive and a DEM
        for p, make in (("dive", seed_mod.dive), ("dem.tif", lambda d: seed_mod.dem(d, ".tif"))):
            if not (seeds_dir / p).exists():
                make(seeds_dir)
    tallies = {n: Tally() for n in names}
    deadline = time.monotonic() + 60.0 * minutes
    work = out / "work"
    k = 0
    while time.monotonic() < deadline and (max_cases is None or k < max_cases):
        for n in names:
            target, tally = TARGETS[n], tallies[n]
            rng = random.Random(f"{seed}:{n}:{k}")
            case_dir = work / f"{n}-{k:06d}"
            shutil.rmtree(case_dir, ignore_errors=True)
            for where, how, outcome in run_case(
                target, seed_paths[n], seeds_dir, case_dir, rng, k % cli_every == 0
            ):
                if where == "reader":
                    tally.cases += 1
                else:
                    tally.cli_cases += 1
                tally.add(outcome)
                tally.add_peak(where, outcome)
                if outcome.kind in FAILURES:
                    keep = out / "failures" / f"{n}-{k:06d}"
                    if not keep.exists():
                        shutil.copytree(case_dir / "input", keep / "input")
                    record = {"target": n, "case": k, "seed": seed, "where": where, "damage": how}
                    record |= {"kind": outcome.kind, "detail": outcome.detail}
                    record |= {"peak_rss_mb": outcome.peak_rss_mb, "rss_bound_mb": RSS_BOUND_MB}
                    with open(keep / "outcome.jsonl", "a") as f:
                        f.write(json.dumps(record) + "\n")
            shutil.rmtree(case_dir, ignore_errors=True)
        k += 1
    shutil.rmtree(work, ignore_errors=True)
    summary = {n: vars(t) for n, t in tallies.items()}
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return tallies
