"""The fuzz loop: damaged copies of each target's seed through its reader (every case) and
its command line (a fixed sample), for a time budget; failures are saved with a reproducer."""

from __future__ import annotations

import json
import random
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

from seaspline.reliability.cli_check import check_cli
from seaspline.reliability.outcome import FAILURES, Outcome, check_call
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


def _names(target: Target, damaged: Path) -> tuple[str, ...]:
    """What an error message must contain: the damaged input's name (nothing for line parsers)."""
    return () if target.expected else (damaged.name,)


def _judge_expected(target: Target, outcome: Outcome) -> Outcome:
    if target.expected and outcome.kind == "error":
        cls = outcome.detail.split(":", 1)[0]
        if cls not in target.expected:
            return Outcome("crash", f"{cls} is not one of {', '.join(target.expected)}: {outcome.detail}")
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
    result = check_call(lambda: target.read(damaged, scratch), _names(target, damaged))
    out.append(("reader", how, _judge_expected(target, result)))
    if result.kind == "error" and (scratch / "dive").exists():
        out[-1] = ("reader", how, Outcome("violation", f"partial output left: {result.detail}"))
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
                if outcome.kind in FAILURES:
                    keep = out / "failures" / f"{n}-{k:06d}"
                    if not keep.exists():
                        shutil.copytree(case_dir / "input", keep / "input")
                    record = {"target": n, "case": k, "seed": seed, "where": where, "damage": how}
                    record |= {"kind": outcome.kind, "detail": outcome.detail}
                    with open(keep / "outcome.jsonl", "a") as f:
                        f.write(json.dumps(record) + "\n")
            shutil.rmtree(case_dir, ignore_errors=True)
        k += 1
    shutil.rmtree(work, ignore_errors=True)
    summary = {n: vars(t) for n, t in tallies.items()}
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return tallies
