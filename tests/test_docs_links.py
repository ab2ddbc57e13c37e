"""The design decisions can be found: docs/decisions/ holds one file per decision, its README.md
indexes every one of them, and every mention of a decision file in the code and the docs names a
file that exists. The single decisions file they replace (2026-12-25) is mentioned nowhere.

Reads text files only (no seaspline import, no subprocess but ``git ls-files``); the repository
root is found from this file's path."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DECISIONS = ROOT / "docs" / "decisions"
INDEX = DECISIONS / "README.md"
#: Where a mention of a decision file must name one that exists.
SEARCHED = ("python", "tests", "crates", "benches", "docs", "README.md")
#: Written in two parts so that this file is not a mention of its own.
OLD_NAME = b"decisions" + b".md"
#: Never searched: version control, build output and caches (as .gitignore).
PRUNED = {
    ".git",
    "target",
    "__pycache__",
    ".venv",
    "venv",
    "node_modules",
    ".pytest_cache",
    ".mypy_cache",
    ".ruff_cache",
    ".hypothesis",
    "dist",
    "build",
    "results",
    "demo-out",
    "seaspline-demo",
}

MENTION = re.compile(r"docs/decisions/([\w.-]+\.md)")
MD_LINK = re.compile(r"\]\(([^)\s#]+)(?:#[^)]*)?\)")
DECISION_NAME = re.compile(r"(\d\d)-[a-z0-9]+(?:-[a-z0-9]+)*\.md")


def _walk(top: Path) -> list[Path]:
    if top.is_file():
        return [top]
    found: list[Path] = []
    for path in sorted(top.iterdir()):
        if path.is_dir():
            if path.name not in PRUNED and not path.name.endswith(".egg-info"):
                found.extend(_walk(path))
        elif path.is_file():
            found.append(path)
    return found


def _text(path: Path) -> str | None:
    """The file's text, or None for a binary file."""
    data = path.read_bytes()
    if b"\0" in data[:8192]:
        return None
    return data.decode("utf-8", errors="replace")


def _repository_files() -> list[Path]:
    """Every file of the repository: git's tracked and untracked-but-not-ignored files, else (no
    git, or not a checkout) a walk of the tree without build output and caches."""
    try:
        out = subprocess.run(
            ["git", "-C", str(ROOT), "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
            capture_output=True,
            check=True,
            timeout=30,
        ).stdout
    except (OSError, subprocess.SubprocessError):
        return _walk(ROOT)
    paths = [ROOT / name for name in out.decode("utf-8", errors="replace").split("\0") if name]
    return [p for p in paths if p.is_file()]


def _decision_files() -> list[Path]:
    return sorted(p for p in DECISIONS.glob("*.md") if p.name != "README.md")


def test_every_decision_file_is_in_the_index_and_every_index_link_exists() -> None:
    assert INDEX.is_file(), f"{INDEX} is missing"
    files = _decision_files()
    assert files, f"no decision files in {DECISIONS}"
    # Named NN-slug.md, numbered 01..N in order without gaps or repeats.
    numbers = []
    for path in files:
        match = DECISION_NAME.fullmatch(path.name)
        assert match, f"{path.name}: not named NN-slug.md"
        numbers.append(int(match.group(1)))
    assert numbers == list(range(1, len(files) + 1)), f"not numbered 01..{len(files):02d}: {numbers}"

    targets = [t for t in MD_LINK.findall(INDEX.read_text(encoding="utf-8")) if "://" not in t]
    dangling = [t for t in targets if not (DECISIONS / t).resolve().is_file()]
    assert not dangling, f"links in {INDEX.relative_to(ROOT)} to missing files: {dangling}"
    linked = {(DECISIONS / t).resolve() for t in targets}
    unlisted = [p.name for p in files if p.resolve() not in linked]
    assert not unlisted, f"decision files not linked from {INDEX.relative_to(ROOT)}: {unlisted}"


def test_every_mentioned_decision_file_exists() -> None:
    missing: list[str] = []
    for top in SEARCHED:
        for path in _walk(ROOT / top):
            text = _text(path)
            if text is None:
                continue
            rel = path.relative_to(ROOT)
            for line_no, line in enumerate(text.splitlines(), 1):
                missing.extend(
                    f"{rel}:{line_no}: docs/decisions/{name}"
                    for name in MENTION.findall(line)
                    if not (DECISIONS / name).is_file()
                )
                # Relative Markdown links into the decisions, e.g. docs/architecture.md's.
                if path.suffix == ".md":
                    missing.extend(
                        f"{rel}:{line_no}: {target}"
                        for target in MD_LINK.findall(line)
                        if "decisions/" in target
                        and "://" not in target
                        and not (path.parent / target).resolve().exists()
                    )
    assert not missing, "mentions of decision files that do not exist:\n" + "\n".join(missing)


def test_no_file_mentions_the_single_decisions_file() -> None:
    this = Path(__file__).resolve()
    mentions = []
    for path in _repository_files():
        if path.resolve() == this:
            continue
        data = path.read_bytes()
        if OLD_NAME in data:
            line_no = data[: data.index(OLD_NAME)].count(b"\n") + 1
            mentions.append(f"{path.relative_to(ROOT)}:{line_no}")
    assert not mentions, (
        "these still name the single decisions file; point them at its split files in docs/decisions/:\n"
        + "\n".join(mentions)
    )
