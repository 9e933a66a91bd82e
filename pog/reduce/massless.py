"""Massless reduction ``J → 0`` of inertias: the dual of the rigid reduction.

A massless body's row ``J ẇ = −R_kᵀ F`` becomes ``R_kᵀ F = 0``, so the forces it joins are
``F = Q_F F1`` with ``Q_F`` spanning ``ker R_kᵀ`` (two springs in series through a massless
body: ``L1 = 1/K_1 + 1/K_2``, m/N).
"""

from __future__ import annotations

from typing import Mapping, Sequence

import sympy as sp

from ..symbolic.collector import without_collector
from ..symbolic import Model
from .transform import ReducedModel
from .engine import _constrain, _resolve_elements

__all__ = ["reduce_massless"]


@without_collector
def reduce_massless(model: Model, elements: Sequence[str] | str, *,
                    keep: Sequence[str | sp.Symbol] | None = None,
                    values: Mapping[str, float] | None = None, name: str | None = None,
                    simplify: bool | None = None) -> ReducedModel:
    """Let inertias (flow stores) go to zero and remove their states: the dual of
    :func:`reduce_rigid`.

    A massless body's row ``J ẇ = −R_kᵀ F`` becomes ``R_kᵀ F = 0`` (here ``R_kᵀ =
    −A[w, F]``), so the forces it joins are ``F = Q_F F1`` with ``Q_F`` spanning the kernel:
    two springs in series through a massless body give ``L1 = 1/K_1 + 1/K_2``. The body must
    carry no friction and no input (its row would not be a pure constraint); its speed is
    then recovered in ``constraint_forces``. ``keep`` names the independent force states
    (default rule as in :func:`reduce_rigid`).
    """
    chosen = _resolve_elements(model, elements, rigid=False)
    return _constrain(model, chosen, kind="massless", keep=keep, values=values, name=name,
                      simplify=simplify, modes={}, notes=[])
