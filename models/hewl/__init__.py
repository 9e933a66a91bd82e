"""hewl: the power-split hybrid electric wheel loader of the reference paper, built with pog.

Subsystems live in their own modules; :func:`planetary_gear_set` builds the planetary gear
set (Sec. II-B) from its radius matrix.
"""

import time as _time

#: when this package's import began (s, epoch): the latest a command can have started,
#: since whatever a shell ran before it ``exec``-ed this interpreter shares its process
_IMPORT_STARTED = _time.time()

from .planetary import planetary_gear_set, planetary_model  # noqa: E402

__all__ = ["planetary_gear_set", "planetary_model"]
