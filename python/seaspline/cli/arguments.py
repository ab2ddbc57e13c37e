"""The pieces every subcommand's parser shares: the subcommand with its description and example,
and the argument types that are more than a number."""

from __future__ import annotations

import argparse
from typing import TypeAlias

#: What ``add_subparsers`` returns: where each subcommand's parser is added.
Subparsers: TypeAlias = "argparse._SubParsersAction[argparse.ArgumentParser]"


def add_subcommand(sub: Subparsers, name: str, help_: str, example: str) -> argparse.ArgumentParser:
    """The subcommand ``name``: ``help_`` is its line in ``seaspline --help`` and, capitalised,
    its description; ``example`` its epilog."""
    return sub.add_parser(
        name,
        help=help_,
        description=help_[0].upper() + help_[1:] + ".",
        epilog=f"example:\n  {example}\n",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )


def parse_cp_per_km(text: str) -> float | str:
    """``--cp-per-km``: a positive number or ``auto``."""
    if text.strip().lower() == "auto":
        return "auto"
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number or 'auto', got {text!r}") from None


def parse_camera_px(text: str) -> tuple[int, int]:
    """``--camera``: WIDTHxHEIGHT in pixels, each 16-4096."""
    w, sep, h = text.strip().lower().partition("x")
    if not (sep and w.isdigit() and h.isdigit() and 16 <= int(w) <= 4096 and 16 <= int(h) <= 4096):
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT in pixels (16-4096 each), got {text!r}")
    return int(w), int(h)
