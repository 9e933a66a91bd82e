"""``python -m pog``: the ``pog`` command (see :mod:`pog.cli`)."""

import sys

from .cli import main

sys.exit(main())
