"""``python -m seaspline.cli``: the same as the ``seaspline`` command."""

import sys

from seaspline.cli.parser import main

sys.exit(main())
