"""The gradient of many expressions at once, each shared subexpression differentiated once.

``sympy.diff(e, x)`` differentiates the tree of ``e`` afresh for each ``x``: a subexpression
shared by several rows of a model's right-hand side, or used twice in one row, is
differentiated at each use and again for each state, and each call walks its result again
(``Derivative`` canonicalises what it built, ``free_symbols`` decides which terms vanish).
:class:`Gradients` applies sympy's own rules of differentiation bottom-up over the
expression graph, once per node: the gradient of a node is the sparse map
``{x: ∂node/∂x}`` over the variables it reads, built from its arguments' gradients,

- ``∂(Σ a_k)/∂x = Σ ∂a_k/∂x``,
- ``∂(Π a_k)/∂x = Σ_k (Π_{j≠k} a_j) ∂a_k/∂x`` (the general Leibniz rule of ``Mul``),
- ``∂(b^e)/∂x = b^e (∂e/∂x · ln b + ∂b/∂x · e / b)``,
- ``∂f(a_1 … a_n)/∂x = Σ_k ∂f/∂a_k · ∂a_k/∂x`` (the function's ``fdiff``, taken once per
  node and argument, not once per variable),
- a ``Piecewise`` branch by branch, its conditions as they are (solver restarts),
- ``∂H(a)/∂x = ∂ sgn(a)/∂x = 0`` (almost everywhere; sympy's ``δ(a)``, which the Jacobian
  drops), ``∂|a|/∂x = sgn(a) ∂a/∂x`` of a real ``a`` (:class:`pog.compile.held.HeldAbs`),

and any other node by ``sympy.diff`` itself. The expressions built are those ``sympy.diff``
builds (the same constructors over the same arguments), so the code generated from them is
the same.
"""

from __future__ import annotations

from typing import Iterable

import sympy as sp
from sympy.core.function import Function
from sympy.functions.elementary.miscellaneous import MinMaxBase

from .held import HeldAbs

__all__ = ["Gradients"]

_CHAIN = (Function._eval_derivative, MinMaxBase._eval_derivative)
_FLAT = (sp.Heaviside, sp.sign)


class Gradients:
    """``gradient(e)``: ``{x: ∂e/∂x}`` for each variable ``x`` of ``variables`` that ``e``
    reads (the entries sympy would not give as zero), memoised by node: build one per set
    of expressions that share subexpressions."""

    def __init__(self, variables: Iterable[sp.Symbol]):
        self.variables = frozenset(variables)
        self._memo: dict[sp.Basic, dict[sp.Basic, sp.Expr]] = {}

    def gradient(self, e: sp.Basic) -> dict[sp.Basic, sp.Expr]:
        hit = self._memo.get(e)
        if hit is None:
            hit = self._memo[e] = self._node(e)
        return hit

    def _node(self, e: sp.Basic) -> dict[sp.Basic, sp.Expr]:
        if not e.args:
            return {e: sp.Integer(1)} if e in self.variables else {}
        if isinstance(e, _FLAT):
            return {}
        if isinstance(e, sp.Piecewise):
            # branch by branch; the conditions are not differentiated
            grads = [self.gradient(ec.args[0]) for ec in e.args]
        elif isinstance(e, (sp.Add, sp.Mul, sp.Pow, HeldAbs)) or \
                type(e)._eval_derivative in _CHAIN:
            grads = [self.gradient(a) for a in e.args]
        else:
            return self._sympy(e)
        wrt = set().union(*grads)
        if not wrt:
            return {}
        out: dict[sp.Basic, sp.Expr] = {}
        zero = sp.Integer(0)
        if isinstance(e, sp.Add):
            for x in wrt:
                out[x] = e.func(*[g.get(x, zero) for g in grads])
        elif isinstance(e, sp.Mul):
            args = e.args
            for x in wrt:
                # Mul's Leibniz rule of order 1: one product per factor that reads x
                out[x] = sp.Add(*[sp.Mul(*args[:k], g[x], *args[k + 1:])
                                  for k, g in enumerate(grads) if x in g])
        elif isinstance(e, sp.Pow):
            b, p = e.args
            for x in wrt:
                db, dp = grads[0].get(x, zero), grads[1].get(x, zero)
                out[x] = e * ((dp * sp.log(b) if dp != 0 else zero) + db * p / b)
        elif isinstance(e, HeldAbs):
            a = e.args[0]
            sgn = sp.sign(a) if a.is_Number else sp.sign(a, evaluate=False)
            for x in wrt:
                out[x] = sgn * grads[0][x]
        elif isinstance(e, sp.Piecewise):
            conds = [ec.args[1] for ec in e.args]
            for x in wrt:
                out[x] = e.func(*[(g.get(x, zero), c) for g, c in zip(grads, conds)])
        else:
            # f(a_1 … a_n): Function's (and Min/Max's) chain rule, ∂f/∂a_k once per node
            partial: dict[int, sp.Expr] = {}
            for x in wrt:
                terms = []
                for k, g in enumerate(grads):
                    da = g.get(x)
                    if da is None:
                        continue
                    if k not in partial:
                        try:
                            partial[k] = e.fdiff(k + 1)
                        except sp.ArgumentIndexError:
                            partial[k] = Function.fdiff(e, k + 1)
                    terms.append(partial[k] * da)
                out[x] = sp.Add(*terms)
        return {x: d for x, d in out.items() if d != 0}

    def _sympy(self, e: sp.Basic) -> dict[sp.Basic, sp.Expr]:
        """A node of another kind: ``sympy.diff`` by each variable it reads."""
        out = {x: sp.diff(e, x) for x in e.free_symbols & self.variables}
        return {x: d for x, d in out.items() if d != 0}


def holds(e: sp.Basic, types: tuple[type, ...], memo: dict) -> bool:
    """Whether ``e`` has a node of one of ``types``, each shared subexpression visited once
    (``Basic.has`` walks a shared subtree at each of its uses); ``memo`` (a dict) shares
    the walk between calls with the same ``types``."""
    hit = memo.get(e)
    if hit is None:
        hit = memo[e] = isinstance(e, types) or any(holds(a, types, memo) for a in e.args)
    return hit
