"""The symbolic layer: a power-oriented graph → its POG state-space model.

``L ẋ = A x + B u + n``, ``y = C x + D u + n_y``: :mod:`pog.symbolic.model` holds the model
as a value (:class:`Model`, where each store's states sit in ``x``: :class:`StateSlot`, its
:class:`PowerBalance` and :class:`PassivityReport`); :mod:`pog.symbolic.derivation` builds it
from a graph (:func:`derive`, with the checks of the coefficients before any algebra).
"""

from .derivation import check_graph, derive, linear_split
from .model import Model, PassivityReport, PowerBalance, StateSlot

__all__ = ["Model", "StateSlot", "PowerBalance", "PassivityReport", "derive", "linear_split",
           "check_graph"]
