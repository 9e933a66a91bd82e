"""Rigid reduction ``K → ∞`` of elastic elements, and their local modes.

A spring row ``K⁻¹ Ḟ = R w`` becomes the constraint ``R w = 0`` as ``K⁻¹ → 0``; the reduced
model is the congruence ``x = T1 x1`` with ``T1 = [Q1; 0]``, ``R Q1 = 0``:
``L1 = Q1ᵀ J Q1``, ``A1 = Q1ᵀ A_ww Q1 − Q1ᵀ J Q̇1``, ``B1 = Q1ᵀ B_w``. The elements are named,
or chosen by their local mode ``ω² = r J_w⁻¹ rᵀ / c`` (rad/s) above a frequency.
"""

from __future__ import annotations

import math
from typing import Mapping, Sequence

import sympy as sp

from ..errors import ReductionError
from ..expr import TIME
from ..symbolic.collector import without_collector
from ..symbolic import Model
from .transform import ReducedModel, _display, _rows, _undefs
from .engine import _constrain, _is_elastic, _numeric_values, _resolve_elements

__all__ = ["reduce_rigid", "local_modes"]


def local_modes(model: Model, values: Mapping[str, float] | None = None, *,
                t: float = 0.0) -> dict[str, float]:
    """The local mode of every elastic element (rad/s), as used by ``reduce_rigid(above=)``.

    For a spring state ``F`` with compliance ``c = L[F, F]`` (``1/K``) tying the states ``w``
    through its row ``r = A[F, w]`` of the power matrix, the bodies taken free (every other
    element removed), the undamped local mode is ``ω² = r J_w⁻¹ rᵀ / c`` with ``J_w = L[w, w]``:
    for a spring between two inertias ``ω² = K (1/J_1 + 1/J_2)``, against a fixed frame
    ``K/J``, through a gear ``K (n²/J_1 + 1/J_2)``. A vector spring reports its lowest mode.
    Values come from the model's parameters, overridden by ``values``; time-varying ones
    are read at ``t`` (give them in ``values``).
    """
    import numpy as np

    vals = _numeric_values(model, values)
    Ar, Lr = _rows(model.A), _rows(model.L)
    out: dict[str, float] = {}
    for b in model.slots:
        if not _is_elastic(b):
            continue
        best = math.inf
        for s in b.indices:
            r = {j: v for j, v in Ar.get(s, {}).items() if j not in b.indices}
            if not r:
                continue
            cols = sorted(r)
            try:
                rv = np.array([_num(r[j], vals, t, b.name) for j in cols])
                Jw = np.array([[_num(Lr.get(i, {}).get(j, sp.Integer(0)), vals, t, b.name)
                                for j in cols] for i in cols])
                c = _num(Lr.get(s, {}).get(s, sp.Integer(0)), vals, t, b.name)
                w2 = float(rv @ np.linalg.solve(Jw, rv)) / c
            except np.linalg.LinAlgError:
                w2 = math.inf
            best = min(best, math.sqrt(w2) if w2 > 0 else 0.0)
        if best < math.inf:
            out[b.name] = best
    return out


def _num(e: sp.Expr, vals: Mapping[sp.Basic, float], t: float, where: str) -> float:
    e = sp.sympify(e).xreplace(vals)
    if e.has(TIME):
        e = e.subs(TIME, t)
    if e.free_symbols or _undefs(e):
        missing = sorted(map(_display, e.free_symbols | _undefs(e)), key=str)
        raise ReductionError(f"the local mode of {where!r} needs values for {', '.join(missing)}",
                             where=where, hint="give them values in the model or pass values="
                                               "{name: value} (SI)")
    return float(e)


@without_collector
def reduce_rigid(model: Model, elements: Sequence[str] | str | None = None, *,
                 above: float | None = None, values: Mapping[str, float] | None = None,
                 keep: Sequence[str | sp.Symbol] | None = None, name: str | None = None,
                 simplify: bool | None = None) -> ReducedModel:
    """Make elastic elements rigid (``K → ∞``) and remove their states.

    A spring row ``K⁻¹ Ḟ = R w`` becomes the constraint ``R w = 0`` as ``K⁻¹ → 0``, with
    ``R = A[spring rows, w]``. The independent states ``w_I`` are kept, the others follow:
    ``w_D = −R_D⁻¹ R_I w_I``, ``x = T1 x1`` with ``T1 = [Q1; 0]`` (zero rows for the spring
    states), ``Q1 = P [I; −R_D⁻¹ R_I]`` exact, and ``R Q1 = 0`` holds symbolically, so the
    constraint forces ``−Rᵀ F`` and any damping ``−Rᵀ B_K R`` on ``R w`` drop out:
    ``L1 = Q1ᵀ J Q1``, ``A1 = Q1ᵀ A_ww Q1 − Q1ᵀ J Q̇1`` (``= −Q1ᵀ B_J Q1`` for constant gears),
    ``B1 = Q1ᵀ B_w``. Degrees of freedom = tied states − rank ``R``.

    Choose the elements by name (``elements``: the springs' names in ``model.slots``), or every
    elastic element whose local mode (see :func:`local_modes`) lies above ``above`` rad/s.
    ``keep`` names the independent states (``["omega_c", "omega_r"]``); otherwise they are
    picked, in each group of tied states, greedily by priority: states driven by an input
    (a nonzero row of ``B``) first, then larger energy coefficient ``L_ii`` with the model's
    values (symbolic ones after numeric ones), then earlier position in ``x``; a state is
    taken as independent when the others can still be solved for. The report says which.
    Raises :class:`~pog.errors.ReductionError` for an unknown or non-elastic element, states
    that are not independent (``R_D`` singular), a dependent set of constraints (rank loss:
    statically indeterminate forces) and a spring driven by a source.
    """
    if (elements is None) == (above is None):
        raise ReductionError("reduce_rigid: give either elements=[names] or above=<rad/s>",
                             hint="elastic elements of this model: " +
                             (", ".join(b.name for b in model.slots if _is_elastic(b)) or "none"))
    modes: dict[str, float] = {}
    notes: list[str] = []
    if above is not None:
        if not isinstance(above, (int, float)) or not above > 0:
            raise ReductionError(f"reduce_rigid: above={above!r} is not a positive frequency",
                                 where="above", hint="a frequency in rad/s, e.g. above=1e4")
        modes = local_modes(model, values)
        chosen = []
        Br, Ar = _rows(model.B), _rows(model.A)
        for b in model.slots:
            if b.name not in modes or not modes[b.name] > above:
                continue
            idx = set(b.indices)
            if any(Br.get(i) for i in idx) or any(j in idx for i in idx for j in Ar.get(i, {})):
                notes.append(f"{b.name} (local mode {modes[b.name]:.4g} rad/s) is driven by a "
                             "source or damped on its own state: kept elastic")
                continue
            chosen.append(b)
        if not chosen:
            low = max(modes.items(), key=lambda kv: kv[1]) if modes else None
            notes.append(f"no elastic element has a local mode above {above:g} rad/s"
                         + (f" (highest: {low[0]} at {low[1]:.4g} rad/s)" if low else ""))
    else:
        assert elements is not None  # checked above: exactly one of elements and above
        chosen = _resolve_elements(model, elements, rigid=True)
    return _constrain(model, chosen, kind="rigid", keep=keep, values=values, name=name,
                      simplify=simplify, modes=modes, notes=notes)
