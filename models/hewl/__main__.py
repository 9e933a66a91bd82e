"""``python -m hewl``: the ``hewl`` command (see :mod:`hewl.cli`)."""

from .cli import run

run()
