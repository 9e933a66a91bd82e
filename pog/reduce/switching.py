"""The state reset at a switch of a piecewise-constant ``T1`` (a gear shift of a rigid
driveline): ``x1⁺ = (T1⁺ᵀ L T1⁺)⁻¹ T1⁺ᵀ L T1⁻ x1⁻``, which conserves the generalized momentum
``T1⁺ᵀ L x`` and dissipates ``ΔE ≥ 0`` (J).
"""

from __future__ import annotations

from typing import Any

import sympy as sp

from ..errors import ReductionError

__all__ = ["switch_reset"]


def switch_reset(T1_minus: Any, T1_plus: Any, L: Any, x1_minus: Any) -> tuple[Any, Any]:
    """State reset at a switch of ``T1`` (a gear shift of a rigid driveline).

    The impulsive constraint force acts in ``ker T1⁺ᵀ``, so the generalized momentum
    ``T1⁺ᵀ L x`` is continuous: ``x1⁺ = (T1⁺ᵀ L T1⁺)⁻¹ T1⁺ᵀ L T1⁻ x1⁻``. The jump dissipates
    ``ΔE = ½ x⁻ᵀ L x⁻ − ½ x⁺ᵀ L x⁺ ≥ 0`` (J), ``x± = T1± x1±``: the reset is the
    ``L``-orthogonal projection of the motion onto the new constraint.

    With numpy arrays (or lists) the result is ``(x1⁺ as a numpy array, ΔE as a float)``;
    with sympy matrices it is ``(x1⁺ as a sympy column, ΔE as a sympy expression)``.
    """
    symbolic = any(isinstance(a, sp.MatrixBase) or isinstance(a, sp.Basic)
                   for a in (T1_minus, T1_plus, L, x1_minus))
    if symbolic:
        Tm, Tp, Lm = sp.Matrix(T1_minus), sp.Matrix(T1_plus), sp.Matrix(L)
        xm = sp.Matrix(x1_minus)
        if xm.cols != 1:
            xm = xm.reshape(len(xm), 1)
        _check_reset_shapes(Tm.shape, Tp.shape, Lm.shape, xm.shape[0])
        L1p = Tp.T * Lm * Tp
        p = Tp.T * Lm * Tm * xm
        xp = L1p.LUsolve(p)
        xp = xp.applyfunc(sp.cancel)
        x_before = Tm * xm
        x_after = Tp * xp
        dE = ((x_before.T * Lm * x_before)[0, 0] - (x_after.T * Lm * x_after)[0, 0]) / 2
        return xp, sp.simplify(dE)
    import numpy as np
    Tm = np.atleast_2d(np.asarray(T1_minus, dtype=float))
    Tp = np.atleast_2d(np.asarray(T1_plus, dtype=float))
    Lm = np.atleast_2d(np.asarray(L, dtype=float))
    xm = np.asarray(x1_minus, dtype=float).reshape(-1)
    if Tm.shape[0] != Lm.shape[0] and Tm.shape[1] == Lm.shape[0]:
        Tm = Tm.T
    if Tp.shape[0] != Lm.shape[0] and Tp.shape[1] == Lm.shape[0]:
        Tp = Tp.T
    _check_reset_shapes(Tm.shape, Tp.shape, Lm.shape, xm.shape[0])
    L1p = Tp.T @ Lm @ Tp
    xp = np.linalg.solve(L1p, Tp.T @ Lm @ Tm @ xm)
    xb, xa = Tm @ xm, Tp @ xp
    dE = 0.5 * float(xb @ Lm @ xb) - 0.5 * float(xa @ Lm @ xa)
    return xp, dE


def _check_reset_shapes(tm, tp, lm, nx1) -> None:
    n = lm[0]
    if lm[0] != lm[1]:
        raise ReductionError(f"switch_reset: L must be square, got {lm[0]}×{lm[1]}")
    if tm[0] != n or tp[0] != n:
        raise ReductionError(f"switch_reset: T1⁻ is {tm[0]}×{tm[1]} and T1⁺ {tp[0]}×{tp[1]}; "
                             f"both need {n} rows (the states of L)")
    if tm[1] != nx1:
        raise ReductionError(f"switch_reset: x1⁻ has {nx1} entries but T1⁻ has {tm[1]} columns")
