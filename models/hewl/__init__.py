"""hewl: the power-split hybrid electric wheel loader of the reference paper, built with pog.

Subsystems live in their own modules; :func:`planetary_gear_set` builds the planetary gear
set (Sec. II-B) from its radius matrix.
"""

from .planetary import planetary_gear_set, planetary_model

__all__ = ["planetary_gear_set", "planetary_model"]
