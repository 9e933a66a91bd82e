"""``python -m hewl``: the ``hewl`` command (see :mod:`hewl.cli`)."""

import sys

from .cli import main

sys.exit(main())
