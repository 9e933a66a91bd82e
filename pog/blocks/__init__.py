"""Control and signal blocks, and closed loops of a POG plant with them.

Blocks are written symbolically, so that a plant and its controllers compile into one
system (:func:`pog.compile.compile_model`) with one exact Jacobian: a PI loop around a stiff
driveline is integrated as a whole, implicitly. A :class:`ClosedLoop` holds a plant model and
blocks; block inputs name signals (block outputs, plant states by display name, plant
outputs, external plant inputs, or ``"t"``), and :meth:`ClosedLoop.drive` connects a signal
to a plant input.

Numeric block arguments become parameters named ``<block>.<argument>`` (``pi.K_P``), so
that gains change without recompiling (``simulate(..., params={"pi.K_P": 2.0})``).
Discrete blocks (:class:`Hysteresis`, :class:`StateMachine`, :class:`ScheduledSwitch`,
:class:`TimeTable` with held values) keep their mode in a run-time variable changed only at
events: zero crossings of their switching functions or scheduled times.

Algebraic loops (a cycle of signals through blocks with direct feed-through, with no state
between) are reported by name (:class:`~pog.errors.AlgebraicLoopError`).
"""

from .base import Block, BlockContext
from .continuous import (PI, Constant, Expression, FirstOrderLag, Gain, RateLimiter,
                         Saturation, Sum)
from .discrete import Hysteresis, ScheduledSwitch, StateMachine
from .loop import ClosedLoop
from .tables import Lookup1D, Lookup2D, TimeTable

__all__ = ["ClosedLoop", "Block", "BlockContext", "Gain", "Sum", "Saturation", "PI",
           "FirstOrderLag", "RateLimiter", "Lookup1D", "Lookup2D", "TimeTable", "Hysteresis",
           "StateMachine", "ScheduledSwitch", "Constant", "Expression"]
