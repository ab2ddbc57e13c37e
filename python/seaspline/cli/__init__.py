"""The ``seaspline`` command line: argparse in :mod:`.parser`, thin typed commands in
:mod:`.commands`; the work lives in the library."""

from seaspline.cli.parser import main

__all__ = ["main"]
