"""Congruence reductions of POG models, ``x = T1 x1``, and gear sets built on them.

Each pass is a function ``Model → ReducedModel`` with a report:

* :func:`congruence` (:mod:`~pog.reduce.transform`) — a ``T1`` of the user's choice:
  ``L1 = T1ᵀ L T1``, ``A1 = T1ᵀ A T1 − T1ᵀ L Ṫ1``, ``B1 = T1ᵀ B``;
* :func:`reduce_rigid` (:mod:`~pog.reduce.rigid`) — stiffness ``K → ∞`` of chosen elastic
  elements (or of every one whose :func:`local_modes` lies above a frequency): the spring rows
  ``K⁻¹ Ḟ = R w`` leave the constraint ``R w = 0``, and ``T1 = [Q1; 0]`` with
  ``Q1 = P [I; −R_D⁻¹ R_I]`` spans its kernel exactly;
* :func:`reduce_massless` (:mod:`~pog.reduce.massless`) — the dual, an inertia ``J → 0``:
  ``0 = −R_kᵀ F`` and the forces ``F = Q_F F1`` span ``ker R_kᵀ``.

Both constraint reductions run on one engine (:mod:`~pog.reduce.engine`): the constraint is
split into independent groups, each solved by sparse Gauss–Jordan elimination. Everything is
exact (sympy) and sparse. :func:`switch_reset` (:mod:`~pog.reduce.switching`) gives the state
reset of a piecewise-constant ``T1`` (a gear shift), and :class:`GearSet`
(:mod:`~pog.reduce.gears`) builds a gear set's model and its rigid reduction from the radius
matrix.
"""

from .transform import ReducedModel, ReductionReport, congruence
from .gears import GearBody, GearSet, GeometryRelation, GeometryWarning, Mesh
from .massless import reduce_massless
from .rigid import local_modes, reduce_rigid
from .switching import switch_reset

__all__ = ["ReducedModel", "ReductionReport", "congruence", "reduce_rigid", "reduce_massless",
           "switch_reset", "local_modes",
           "GearSet", "GearBody", "Mesh", "GeometryRelation", "GeometryWarning"]
